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
import multiprocessing as mp
import statistics
import sys
import time

import torch

from bench_identify import _burn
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
    print("| machine | model | threads as set | one thread | ratio |\n| --- | --- | --- | --- | --- |")
    ests = {m: ESTIMATORS[m](robot="ur5", epochs=3, seed=0).fit(runs, masses) for m in a.models.split(",")}
    for label in ("quiet", "busy (2 processes of BLAS products beside)"):
        stop, jobs = mp.Event(), []
        if label != "quiet":
            jobs = [mp.Process(target=_burn, args=(stop,), daemon=True) for _ in range(2)]
            for j in jobs:
                j.start()
            time.sleep(1.0)
        for name, est in ests.items():
            est.predict([r.unknown[0]])
            as_set, one = [], []
            for _ in range(a.rounds):
                t0 = time.perf_counter()
                type(est).predict.__wrapped__(est, [r.unknown[0]])
                as_set.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                est.predict([r.unknown[0]])
                one.append(time.perf_counter() - t0)
            ma, mb = statistics.median(as_set), statistics.median(one)
            print(f"| {label} | {name} | {ma * 1e3:.1f} | {mb * 1e3:.1f} | {ma / mb:.2f} |")
        stop.set()
        for j in jobs:
            j.join()
    return 0


if __name__ == "__main__":
    sys.exit(main())
