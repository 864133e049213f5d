"""Each method's errors on the model-mismatch suite member by member, read from a benchmark's
results.json (`payloadid benchmark robust ... --out DIR`): the RMSE over each member's
unknown payloads (g) and their largest relative error (%), and on how many members each
method is above the first method given on either.

    .venv/bin/python benchmarks/bench_members.py DIR/results.json [--methods TS,physics_fno]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def member_errors(doc: dict) -> dict[str, dict[str, np.ndarray]]:
    """{method label: {member: (estimate - truth, truth) in kg, (2, n)}} of the robust suite."""
    raw = doc["suites"]["robust"]["raw"]
    out: dict[str, dict[str, np.ndarray]] = {}
    for group in ("classical", "networks"):
        for r in raw.get(group, {}).values():
            for test, t in r["tests"].items():
                truth = np.asarray(t["truth"], float)
                out.setdefault(r["label"], {})[test.split("/", 1)[1]] = np.stack(
                    [np.asarray(t["estimate"], float) - truth, truth])
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", type=Path)
    ap.add_argument("--methods", default="TS,physics_fno", help="comma-separated method labels, the first the base")
    a = ap.parse_args(argv)
    errs = member_errors(json.loads(a.results.read_text()))
    methods = [m for m in a.methods.split(",") if m]
    missing = [m for m in methods if m not in errs]
    if missing:
        print(f"{a.results}: no robust results for {', '.join(missing)} (it has {', '.join(errs)}).", file=sys.stderr)
        sys.exit(2)
    members = [m for m in errs[methods[0]] if all(m in errs[k] for k in methods)]

    def rmse(e):  # g
        return float(np.sqrt(np.mean(e[0] ** 2))) * 1e3

    def worst(e):  # %
        return float(np.max(np.abs(e[0]) / e[1])) * 100

    print(f"{'member':26s}" + "".join(f" {m[:14] + ' RMSE g':>21s} {m[:14] + ' max %':>20s}" for m in methods))
    for mb in members:
        print(f"{mb:26s}" + "".join(f" {rmse(errs[m][mb]):21.1f} {worst(errs[m][mb]):20.3f}" for m in methods))
    base = methods[0]
    for m in methods[1:]:
        above = [mb for mb in members if rmse(errs[m][mb]) > rmse(errs[base][mb])]
        above_w = [mb for mb in members if worst(errs[m][mb]) > worst(errs[base][mb])]
        pooled = {k: float(np.sqrt(np.mean(np.concatenate([errs[k][mb][0] for mb in members]) ** 2))) * 1e3
                  for k in (base, m)}
        print(f"{m}: RMSE above {base}'s on {len(above)} of {len(members)} members ({', '.join(above) or 'none'}); "
              f"largest relative error above on {len(above_w)}; over every member's payloads "
              f"{pooled[m]:.1f} g RMSE against {pooled[base]:.1f} g")


if __name__ == "__main__":
    main()
