"""How the stated std of each method sizes its errors, read from a benchmark's results.json
(`payloadid benchmark ... --out DIR`): per suite, method and test (the mismatch suite's
members pooled), the median stated std (g, and % of the mass), the RMS of the errors in
stated std (about 1 where the std is sized to the errors, below 1 where it is wider) and
the coverage of 2 std.

    .venv/bin/python benchmarks/bench_std.py DIR/results.json [--methods ts,physics_fno]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def rows(doc: dict, methods=None) -> list[dict]:
    """One row a (suite, method, test) whose raw results hold estimates, stds and truths."""
    out = []
    for suite, s in doc["suites"].items():
        found: dict[tuple[str, str], list[dict]] = {}

        def walk(o, test=""):
            if isinstance(o, dict):
                if o.get("method") and isinstance(o.get("tests"), dict):
                    if methods is None or o["method"] in methods:
                        for name, t in o["tests"].items():
                            key = "robust (every member)" if name.startswith("robust/") else name
                            found.setdefault((o["label"], key), []).append(t)
                    return
                for v in o.values():
                    walk(v)

        walk(s.get("raw", {}))
        for (label, test), ts in found.items():
            e, sd, tr = (np.concatenate([np.asarray(t[k], float) for t in ts]) for k in ("estimate", "std", "truth"))
            ok = (sd > 0) & (tr > 0)  # a refused run states no std; an unloaded one has no relative error
            if not ok.any():
                continue
            z = (e[ok] - tr[ok]) / sd[ok]
            out.append({"suite": suite, "method": label, "test": test, "n": int(ok.sum()),
                        "median_std_g": float(np.median(sd[ok])) * 1e3,
                        "median_std_pct": float(np.median(sd[ok] / tr[ok])) * 100,
                        "rms_z": float(np.sqrt(np.mean(z ** 2))), "coverage": float(np.mean(np.abs(z) <= 2))})
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", type=Path)
    ap.add_argument("--methods", default="", help="comma-separated method names (default: every one)")
    a = ap.parse_args(argv)
    methods = {m for m in a.methods.split(",") if m} or None
    print(f"{'suite':8s} {'method':22s} {'test':28s} {'n':>4s} {'median std g':>13s} {'% of mass':>10s} "
          f"{'RMS z':>6s} {'cover':>6s}")
    for r in rows(json.loads(a.results.read_text()), methods):
        print(f"{r['suite']:8s} {r['method']:22s} {r['test'][:28]:28s} {r['n']:4d} {r['median_std_g']:13.2f} "
              f"{r['median_std_pct']:10.3f} {r['rms_z']:6.2f} {r['coverage']:6.0%}")


if __name__ == "__main__":
    main()
