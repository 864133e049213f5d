"""One exception type for every user-facing problem.

Its message is a single sentence that names the file, line or field at fault; the CLI
prints it and exits with code 2, never a traceback.
"""

import json
from pathlib import Path


class PayloadIDError(ValueError):
    """A problem with the user's input (robot name, file, field, limit)."""


def read_json_file(path, what: str, fields: tuple[str, ...]) -> dict:
    """A payloadid JSON file (calibration, baseline, ...) as a dict, or one sentence naming
    the file: unreadable, not JSON, or without the fields that make it one."""
    p = Path(path)
    try:
        d = json.loads(p.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise PayloadIDError(f"{p}: not a readable {what} file ({e}).") from None
    if not isinstance(d, dict) or any(f not in d for f in fields):
        names = " and ".join(repr(f) for f in fields)
        raise PayloadIDError(f"{p}: not a payloadid {what} file (no {names} fields).")
    return d
