"""Readers for robot logs, with format auto-detection.

Formats: 'payloadid' (our Parquet), 'rtde' (UR RTDE record CSV, space- or comma-separated,
header of RTDE field names), 'ur31' (the 31-column headerless UR log: t, q, qd, current,
target current, target torque), 'generic' (CSV or Parquet with a column mapping).
Every problem names the file and line; a truncated last line is reported and skipped.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from payloadid.errors import PayloadIDError
from payloadid.recording.record import SIGNALS, Recording

FORMATS = ("payloadid", "rtde", "ur31", "generic")

# RTDE output field -> our signal name.
RTDE_FIELDS = {
    "actual_q": "q", "actual_qd": "qd", "actual_current": "current", "joint_control_output": "control_current",
    "target_q": "q_target", "target_qd": "qd_target", "target_qdd": "qdd_target", "target_current": "current_target",
    "target_moment": "torque_target",
}
SIGNAL_TO_RTDE = {v: k for k, v in RTDE_FIELDS.items()}
UR31_LAYOUT = [("q", 1), ("qd", 7), ("current", 13), ("current_target", 19), ("torque_target", 25)]


def detect_format(path) -> str:
    p = Path(path)
    if p.suffix.lower() == ".parquet":
        import pyarrow.parquet as pq

        try:
            md = pq.read_schema(str(p)).metadata or {}
        except Exception:
            raise PayloadIDError(f"{p} is not a readable Parquet file.") from None
        return "payloadid" if b"payloadid" in md else "generic"
    first = _first_line(p)
    if re.search(r"[A-Za-z_]{3,}", first):
        return "rtde"
    fields = first.split(",")
    if len(fields) == 31:
        return "ur31"
    raise PayloadIDError(
        f"{p} line 1: not a recording payloadid knows (no RTDE header, and {len(fields)} comma-separated "
        "fields where the headerless UR log has 31); use --format generic with a column mapping."
    )


def _first_line(p: Path) -> str:
    if not p.is_file():
        raise PayloadIDError(f"{p} does not exist.")
    with open(p, "rb") as f:
        raw = f.readline(1 << 16)
    try:
        line = raw.decode("utf-8").strip()
    except UnicodeDecodeError:
        raise PayloadIDError(f"{p} is not a text recording (line 1 is not UTF-8 text).") from None
    if not line:
        raise PayloadIDError(f"{p} is empty.")
    return line


def read_recording(path, format: str | None = None, mapping: dict | None = None, robot: str | None = None) -> Recording:
    p = Path(path)
    fmt = format or detect_format(p)
    if fmt not in FORMATS:
        raise PayloadIDError(f"unknown format {fmt!r}; choose one of {', '.join(FORMATS)}.")
    if fmt in ("ur31", "rtde") or (fmt == "generic" and p.suffix.lower() != ".parquet"):
        _first_line(p)  # exists, not empty, text
    if fmt == "payloadid":
        import pyarrow.parquet as pq

        try:
            table = pq.read_table(str(p))
        except Exception:
            raise PayloadIDError(f"{p} is not a readable Parquet file.") from None
        rec = Recording.from_table(table, source=str(p))
    elif fmt == "ur31":
        rec = _read_ur31(p)
    elif fmt == "rtde":
        rec = _read_rtde(p)
    else:
        rec = _read_generic(p, mapping)
    if robot:
        rec.meta["robot"] = robot
    rec.meta.setdefault("source", str(p))
    rec.meta["format"] = fmt
    return rec


ABSURD = 1e6  # no joint signal (rad, rad/s, A, N.m) or log time (s) reaches this: a corrupt value
MIN_ROWS = 10


def _parse_rows(p: Path, lines: list[str], start: int, delim: str | None, n_fields: int, time_col: int = 0):
    """Float rows; line numbers are 1-based file lines. A row that does not parse, holds a
    non-finite or absurd value, or whose time does not go past the last good row's (a clock
    that jumps back and resumes) is dropped; each block of such rows is reported once with
    its lines and the time gap it leaves. Fails only when too little good data remains."""
    rows, linenos, bad = [], [], []  # bad: (line, reason)
    for i, line in enumerate(lines):
        lineno = start + i
        if not line.strip():
            continue
        parts = line.split(delim) if delim else line.split()
        last = i == len(lines) - 1 or not any(l.strip() for l in lines[i + 1:])
        if len(parts) != n_fields:
            if last and len(parts) < n_fields:
                bad.append((lineno, f"truncated last line ({len(parts)} of {n_fields} fields)"))
                continue
            if not rows and not bad and len(parts) in (1, n_fields * 2 - 1):
                raise PayloadIDError(f"{p} line {lineno}: expected {n_fields} fields, found {len(parts)} "
                                     "(is the delimiter right?).")
            bad.append((lineno, f"expected {n_fields} fields, found {len(parts)}"))
            continue
        try:
            vals = [float(x) for x in parts]
        except ValueError:
            word = next(x for x in parts if not _isfloat(x))
            bad.append((lineno, f"unreadable last line (value {word!r})" if last else f"{word!r} is not a number"))
            continue
        arr = np.asarray(vals)
        if not np.all(np.isfinite(arr)):
            col = int(np.argmax(~np.isfinite(arr))) + 1
            bad.append((lineno, f"column {col} is {parts[col - 1]!r}, not a finite number"))
            continue
        if np.any(np.abs(arr) > ABSURD):
            col = int(np.argmax(np.abs(arr) > ABSURD)) + 1
            bad.append((lineno, f"column {col} is {parts[col - 1]}, not a plausible value"))
            continue
        if rows and vals[time_col] <= rows[-1][time_col]:
            bad.append((lineno, f"time {vals[time_col]:.6g} s does not increase (previous {rows[-1][time_col]:.6g} s)"))
            continue
        rows.append(vals)
        linenos.append(lineno)
    n_all = len(rows) + len(bad)
    if bad and (len(rows) < MIN_ROWS or len(rows) < 0.5 * n_all):
        raise PayloadIDError(f"{p} line {bad[0][0]}: {bad[0][1]}; {len(bad)} of {n_all} rows are unusable and only "
                             f"{len(rows)} good rows remain, too few to use.")
    if not rows:
        raise PayloadIDError(f"{p} holds no samples.")
    data = np.array(rows)
    return data, _block_report(p, bad, data[:, time_col], np.asarray(linenos)), start


def _block_report(p: Path, bad, t: np.ndarray, linenos: np.ndarray) -> list[str]:
    """One sentence per block of consecutive dropped lines: which lines, why, the time gap."""
    out, k = [], 0
    while k < len(bad):
        j = k
        while j + 1 < len(bad) and bad[j + 1][0] <= bad[j][0] + 2:  # blank lines do not split a block
            j += 1
        a, b = bad[k][0], bad[j][0]
        before, after = np.flatnonzero(linenos < a), np.flatnonzero(linenos > b)
        gap = ""
        if len(before) and len(after):
            gap = f", leaving a gap of {t[after[0]] - t[before[-1]]:.3f} s"
        where = f"line {a}" if a == b else f"lines {a}-{b}"
        n = j - k + 1
        out.append(f"{p} {where}: {n} row{'s' if n > 1 else ''} dropped ({bad[k][1]}{'; ...' if n > 1 else ''})"
                   f"{gap}.")
        k = j + 1
    return out


def _check_time(p: Path, t: np.ndarray, first_line: int):
    d = np.diff(t)
    if np.any(d <= 0):
        k = int(np.argmax(d <= 0)) + 1
        raise PayloadIDError(f"{p} line {first_line + k}: time {t[k]:.6g} s does not increase (previous {t[k - 1]:.6g} s).")


def _read_ur31(p: Path) -> Recording:
    lines = p.read_text(errors="replace").splitlines()
    data, problems, start = _parse_rows(p, lines, 1, ",", 31)
    sig = {name: data[:, c:c + 6] for name, c in UR31_LAYOUT}
    rec = Recording(data[:, 0] - data[0, 0], sig, {"t0": float(data[0, 0])}, problems)
    return rec


def _read_rtde(p: Path) -> Recording:
    lines = p.read_text(errors="replace").splitlines()
    header = lines[0].strip()
    delim = "," if "," in header else (None if re.search(r"\s", header) else "?")
    if delim == "?":
        raise PayloadIDError(f"{p} line 1: the header does not split on commas or spaces (wrong delimiter?).")
    cols = [c.strip() for c in (header.split(delim) if delim else header.split())]
    if "timestamp" not in cols:
        raise PayloadIDError(f"{p} line 1: an RTDE recording needs a 'timestamp' column; found {', '.join(cols[:6])}"
                             + (" ..." if len(cols) > 6 else "") + ".")
    data, problems, _ = _parse_rows(p, lines[1:], 2, delim, len(cols), cols.index("timestamp"))
    t = data[:, cols.index("timestamp")]
    sig, unknown = {}, []
    groups: dict[str, dict[int, int]] = {}
    for k, c in enumerate(cols):
        m = re.fullmatch(r"(.+)_(\d+)", c)
        if m and m.group(1) in RTDE_FIELDS:
            groups.setdefault(m.group(1), {})[int(m.group(2))] = k
        elif c != "timestamp":
            unknown.append(c)
    if not groups:
        raise PayloadIDError(f"{p} line 1: none of the columns is a known RTDE joint field "
                             f"({', '.join(list(RTDE_FIELDS)[:3])}, ...).")
    for f, idx in groups.items():
        js = sorted(idx)
        if js != list(range(len(js))):
            raise PayloadIDError(f"{p} line 1: {f} has joints {js}; expected 0..{len(js) - 1}.")
        sig[RTDE_FIELDS[f]] = data[:, [idx[j] for j in js]]
    if unknown:
        problems.append(f"{p}: ignored columns not used by payloadid: {', '.join(unknown[:8])}"
                        + (" ..." if len(unknown) > 8 else "") + ".")
    return Recording(t - t[0], sig, {"t0": float(t[0])}, problems)


def _read_generic(p: Path, mapping: dict | None) -> Recording:
    """mapping: {'t': column, 'q': [col0, ..., col5], ...}; columns by name (CSV header / Parquet)."""
    if not mapping or "t" not in mapping:
        raise PayloadIDError(f"{p}: the generic format needs a column mapping with at least 't' and one signal.")
    if p.suffix.lower() == ".parquet":
        import pyarrow.parquet as pq

        table = pq.read_table(str(p))
        get = {c: table.column(c).to_numpy().astype(float) for c in table.column_names}
        first = 0
    else:
        import pandas as pd

        try:
            df = pd.read_csv(p, sep=None, engine="python")
        except Exception as e:
            raise PayloadIDError(f"{p}: cannot be read as CSV ({str(e).splitlines()[0]}).") from None
        get = {c: df[c].to_numpy(dtype=float) for c in df.columns if df[c].dtype.kind in "fiu"}
        first = 2
    for k, v in mapping.items():
        if k != "t" and k not in SIGNALS:
            raise PayloadIDError(f"column mapping: {k!r} is not a signal; signals are t, {', '.join(SIGNALS)}.")
        for c in [v] if isinstance(v, str) else v:
            if c not in get:
                raise PayloadIDError(f"{p}: mapped column {c!r} (for {k}) is not a numeric column of the file.")
            bad = ~np.isfinite(get[c])
            if bad.any():
                raise PayloadIDError(f"{p} line {int(np.argmax(bad)) + first}: column {c!r} is not a finite number.")
    t = get[mapping["t"]]
    _check_time(p, t, first)
    sig = {k: np.column_stack([get[c] for c in v]) for k, v in mapping.items() if k != "t"}
    return Recording(t - t[0], sig, {"t0": float(t[0])})


def write_rtde_csv(rec: Recording, path, delimiter: str = " ") -> None:
    """Write as UR's RTDE recorder does: a header of RTDE field names, one row per sample."""
    cols, data = ["timestamp"], [rec.t + rec.meta.get("t0", 0.0)]
    for s in SIGNALS:
        if s in rec.signals:
            for j in range(rec.dof):
                cols.append(f"{SIGNAL_TO_RTDE[s]}_{j}")
                data.append(rec.signals[s][:, j])
    arr = np.column_stack(data)
    np.savetxt(path, arr, delimiter=delimiter, header=delimiter.join(cols), comments="", fmt="%.17g")


def _isfloat(x: str) -> bool:
    try:
        float(x)
        return True
    except ValueError:
        return False


def describe(rec: Recording) -> list[str]:
    """What `payloadid inspect` prints."""
    dt = np.diff(rec.t)
    head = f"samples: {rec.n_samples}, joints: {rec.dof}, duration {rec.t[-1] - rec.t[0]:.3f} s"
    if len(dt):
        med = float(np.median(dt))
        gaps = int(np.sum(dt > 1.5 * med))
        head += (f", rate {1 / med:.2f} Hz (median step {med * 1e3:.2f} ms, min {dt.min() * 1e3:.2f}, "
                 f"max {dt.max() * 1e3:.2f})")
    else:
        gaps = 0
        head += " (a single sample: no rate; too short to identify anything)"
    out = [
        f"source: {rec.meta.get('source', '?')} (format {rec.meta.get('format', '?')})",
        head,
        f"gaps longer than 1.5 steps: {gaps}",
        "signals: " + ", ".join(rec.signals),
        "missing: " + (", ".join(rec.missing) if rec.missing else "none"),
    ]
    for k in ("robot", "scenario", "seed", "payload"):
        if k in rec.meta:
            out.append(f"{k}: {rec.meta[k]}")
    out += [f"problem: {x}" for x in rec.problems] or ["problems: none"]
    return out
