"""Running suites into a folder: results.json (every figure with its config, seeds, software
versions, machine and wall times), figures/*.png, report.html (self-contained: images inline,
no network) and report.md."""

from __future__ import annotations

import base64
import html
import json
import os
import platform
import shutil
import time
from dataclasses import asdict
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path

import numpy as np

from payloadid.errors import PayloadIDError
from payloadid.evaluation.suites import SIZES, SUITES, Context, SuiteResult, check_suite

SCHEMA_VERSION = 1
PACKAGES = ("payloadid", "numpy", "scipy", "pin", "mujoco", "torch", "onnxruntime", "matplotlib", "ray")


def software() -> dict:
    out = {"python": platform.python_version()}
    for p in PACKAGES:
        try:
            out[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            pass
    return out


def machine() -> dict:
    return {"platform": platform.platform(), "processor": platform.machine(), "cpus": os.cpu_count()}


def prepare_out(out: Path, force: bool) -> Path:
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise PayloadIDError(f"--out {out} is a file, not a folder.")
    if out.exists() and any(out.iterdir()):
        if not force:
            raise PayloadIDError(f"--out {out} exists and is not empty; pass --force to overwrite it.")
        for name in ("results.json", "report.html", "report.md"):
            (out / name).unlink(missing_ok=True)
        shutil.rmtree(out / "figures", ignore_errors=True)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    return out


def run_benchmark(suite: str, out: Path, quick: bool = False, force: bool = False, executor=None, methods=None,
                  real_data: Path | None = None, seed: int = 0, log=print, sizes=None, title: str | None = None,
                  command: str | None = None) -> dict:
    """Run a suite (or 'all') and write its results and report to out; returns results.json's content."""
    names = check_suite(suite)
    sizes = sizes or SIZES["quick" if quick else "full"]
    if real_data is not None and not Path(real_data).is_dir():
        raise PayloadIDError(f"--real-data {real_data} is not a folder.")
    out = prepare_out(out, force)
    ctx = Context(sizes, seed=seed, executor=executor, methods=methods, real_data=real_data, log=log)
    t0 = time.perf_counter()
    doc = {
        "schema_version": SCHEMA_VERSION, "title": title or f"payloadid benchmark: {suite}",
        "command": command, "suite": suite, "sizes": asdict(sizes), "seed": seed, "methods": methods,
        "executor": ctx.executor.describe(), "software": software(), "machine": machine(),
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"), "wall_s": 0.0, "suites": {},
    }
    try:
        for n in names:
            log(f"suite {n} ({sizes.name})")
            t1 = time.perf_counter()
            r: SuiteResult = SUITES[n](ctx)
            r.parts["total"] = round(time.perf_counter() - t1, 2)
            figs = {}
            for name, (caption, png) in r.figures.items():
                (out / "figures" / f"{name}.png").write_bytes(png)
                figs[name] = {"caption": caption, "file": f"figures/{name}.png"}
            doc["suites"][r.name] = {"description": SUITES[r.name].description,
                                     "tables": [t.to_dict() for t in r.tables], "figures": figs,
                                     "parts_s": r.parts, "notes": r.notes, "raw": _plain(r.raw)}
            doc["wall_s"] = round(time.perf_counter() - t0, 1)
            write_report(doc, out)  # after every suite: a run cut short keeps what finished
    finally:
        ctx.close()
    return doc


def write_report(doc: dict, out: Path) -> None:
    (out / "results.json").write_text(json.dumps(doc, indent=1, allow_nan=False, default=_json_default))
    (out / "report.md").write_text(markdown(doc))
    (out / "report.html").write_text(html_page(doc, out))


def _plain(x):
    """NaN and infinities as null, numpy as Python: results.json is strict JSON."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    return x


def _json_default(x):
    return _plain(x) if isinstance(x, (np.ndarray, np.generic)) else str(x)


def _cell(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) < 1e5 else f"{v:.3e}"
    return str(v)


def _header(doc) -> list[str]:
    sw = ", ".join(f"{k} {v}" for k, v in doc["software"].items())
    m = doc["machine"]
    return [f"Date {doc['date']}; sizes `{doc['sizes']['name']}`; seed {doc['seed']}; executor "
            f"{doc['executor'].get('executor')}; wall time {doc['wall_s']:.0f} s.",
            f"Machine: {m['platform']}, {m['cpus']} CPUs. Software: {sw}."]


def markdown(doc: dict) -> str:
    lines = [f"# {doc['title']}", ""] + _header(doc) + [""]
    if doc.get("command"):
        lines += ["Command:", "", f"    {doc['command']}", ""]
    for name, s in doc["suites"].items():
        lines += [f"## Suite `{name}`", "", s["description"] + ".", ""]
        lines += ["Wall time of each part: " + ", ".join(f"{k} {v:.0f} s" for k, v in s["parts_s"].items()) + ".", ""]
        lines += [f"- {n}" for n in s["notes"]] + ([""] if s["notes"] else [])
        for t in s["tables"]:
            lines += [f"### {t['title']}", ""]
            if t["rows"]:
                lines += ["| " + " | ".join(t["columns"]) + " |", "|" + " --- |" * len(t["columns"])]
                lines += ["| " + " | ".join(_cell(v) for v in row) + " |" for row in t["rows"]]
                lines += [""]
            if t["note"]:
                lines += [t["note"], ""]
            if t["theirs"]:
                lines += ["Columns marked *theirs* are the seed's published figures, on its own robot.", ""]
        for fname, f in s["figures"].items():
            lines += [f"![{f['caption']}]({f['file']})", ""]
    return "\n".join(lines)


def html_page(doc: dict, out: Path) -> str:
    e = html.escape
    parts = ["<!DOCTYPE html>", "<html lang='en'><head><meta charset='utf-8'>", f"<title>{e(doc['title'])}</title>",
             "<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}"
             "table{border-collapse:collapse;margin:0.5em 0 1em;font-size:13px}"
             "td,th{border:1px solid #bbb;padding:3px 7px;text-align:right}th{background:#eee}"
             "td:first-child,th:first-child{text-align:left}.theirs{background:#fff4dc}"
             "img{max-width:100%;border:1px solid #ddd}.note{color:#555;font-size:13px}</style>",
             "</head><body>", f"<h1>{e(doc['title'])}</h1>"]
    parts += [f"<p>{e(x)}</p>" for x in _header(doc)]
    if doc.get("command"):
        parts.append(f"<pre>{e(doc['command'])}</pre>")
    for name, s in doc["suites"].items():
        parts += [f"<h2 id='{e(name)}'>Suite {e(name)}</h2>", f"<p>{e(s['description'])}.</p>",
                  "<p class='note'>Wall time of each part: "
                  + e(", ".join(f"{k} {v:.0f} s" for k, v in s["parts_s"].items())) + ".</p>"]
        parts += [f"<p class='note'>{e(n)}</p>" for n in s["notes"]]
        for t in s["tables"]:
            parts.append(f"<h3>{e(t['title'])}</h3>")
            if t["rows"]:
                theirs = {k for k, c in enumerate(t["columns"]) if c in t["theirs"]}
                parts.append("<table><tr>" + "".join(
                    f"<th{' class=theirs' if k in theirs else ''}>{e(c)}</th>" for k, c in enumerate(t["columns"]))
                    + "</tr>")
                for row in t["rows"]:
                    parts.append("<tr>" + "".join(f"<td{' class=theirs' if k in theirs else ''}>{e(_cell(v))}</td>"
                                                  for k, v in enumerate(row)) + "</tr>")
                parts.append("</table>")
            if t["note"]:
                parts.append(f"<p class='note'>{e(t['note'])}</p>")
            if t["theirs"]:
                parts.append("<p class='note'>Shaded columns are the seed's published figures, on its own robot.</p>")
        for fname, f in s["figures"].items():
            data = base64.b64encode((out / f["file"]).read_bytes()).decode()
            parts.append(f"<figure><img alt='{e(f['caption'])}' src='data:image/png;base64,{data}'>"
                         f"<figcaption class='note'>{e(f['caption'])}</figcaption></figure>")
    parts.append("</body></html>")
    return "\n".join(parts)
