"""One exception type for every user-facing problem.

Its message is a single sentence that names the file, line or field at fault; the CLI
prints it and exits with code 2, never a traceback.
"""


class PayloadIDError(ValueError):
    """A problem with the user's input (robot name, file, field, limit)."""
