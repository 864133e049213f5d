"""Foundation benchmarks: payload regressor speed and UR5 excitation design time.

Run: .venv/bin/python benchmarks/bench_foundation.py
Prints ratios measured in this one run (the machines are noisy; compare ratios, not times).
"""

import os
import time

import numpy as np
import pinocchio as pin

from payloadid.dynamics import Dynamics
from payloadid.excitation import ExcitationConfig, design_excitation
from payloadid.robots import get_robot


def best_of(fn, repeat=7):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main():
    dyn = Dynamics(get_robot("ur5"))
    res = design_excitation(dyn, ExcitationConfig(maxiter=20))
    t, q, qd, qdd = res.trajectory.sample(125.0)
    n = len(t)
    m, d = dyn.model, dyn.data

    def rnea_loop():
        for k in range(n):
            pin.rnea(m, d, q[k], qd[k], qdd[k])

    t_rnea = best_of(rnea_loop)
    t_pay = best_of(lambda: dyn.payload_regressor(q, qd, qdd))
    print(f"payload regressor, UR5, {n} samples: {t_pay / n * 1e6:.2f} us/sample; "
          f"plain pin.rnea loop {t_rnea / n * 1e6:.2f} us/sample; ratio {t_pay / t_rnea:.2f}x")

    t0 = time.perf_counter()
    full = design_excitation(dyn, ExcitationConfig(), stored=False)  # the search itself, not the stored design
    secs = time.perf_counter() - t0
    print(f"UR5 excitation design (K=5, 150 SLSQP iterations max, {full.iterations} used): {secs:.1f} s "
          f"on {os.cpu_count()} cores; condition number {full.cond_initial:.1f} -> {full.cond:.2f}")


if __name__ == "__main__":
    main()
