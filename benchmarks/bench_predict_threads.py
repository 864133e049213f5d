"""One network prediction with torch and BLAS on one thread (what predict does) against the
threads as the process has them (predict undecorated), in turn, on a quiet machine and
beside two processes of BLAS products (a busy one).

    .venv/bin/python benchmarks/bench_predict_threads.py [--models physics_fno,ffnn] [--rounds 15]

Each model is trained for a few epochs on a short UR5 twin member (unloaded, reference and
four payloads, 9.6 s each): the time of a prediction does not depend on how well it is
trained. Prints the median ms of each and their ratio.
"""

from __future__ import annotations

import argparse
import sys

import torch

from bench_identify import threads_table
from payloadid.neural import ESTIMATORS
from payloadid.sim.suite import MEMBERS, run_member


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default="physics_fno,ffnn")
    ap.add_argument("--rounds", type=int, default=15)
    a = ap.parse_args(argv)
    unknown = [m for m in a.models.split(",") if m not in ESTIMATORS]
    if unknown:
        print(f"--models: no model named {', '.join(unknown)}; the models are {', '.join(ESTIMATORS)}.",
              file=sys.stderr)
        return 2
    r = run_member(MEMBERS["ur5-default"], duration=9.6, maxiter=8)
    runs = [r.unloaded, r.reference, *r.unknown]
    masses = [0.0, r.reference_mass, *r.masses]
    print(f"torch threads as set: {torch.get_num_threads()}\n")
    ests = {m: ESTIMATORS[m](robot="ur5", epochs=3, seed=0).fit(runs, masses) for m in a.models.split(",")}
    rec = [r.unknown[0]]
    threads_table({name: ((lambda e=e: e.predict(rec)), (lambda e=e: type(e).predict.__wrapped__(e, rec)))
                   for name, e in ests.items()}, a.rounds, "model")
    return 0


if __name__ == "__main__":
    sys.exit(main())
