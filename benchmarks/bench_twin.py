"""Twin speed as a multiple of real time, one core: single runs and lockstep batches.

Run: .venv/bin/python benchmarks/bench_twin.py
"""

import time

from payloadid.dynamics import Dynamics
from payloadid.excitation import ExcitationConfig, design_excitation
from payloadid.robots import get_robot
from payloadid.sim import Twin, TwinConfig, payload_link


def main():
    for name in ("ur5", "efort_qh165"):
        spec = get_robot(name)
        traj = design_excitation(Dynamics(spec), ExcitationConfig(maxiter=10)).trajectory
        for label, cfg in (("all effects on", TwinConfig()), ("ideal (perfect tracking)", TwinConfig.ideal())):
            twin = Twin(spec, cfg, seed=0)
            best = float("inf")
            for r in range(3):
                t0 = time.perf_counter()
                twin.run(traj, payload_link(2.0), run=r)
                best = min(best, time.perf_counter() - t0)
            print(f"{name}, {label}: {traj.duration:.1f} s simulated in {best:.3f} s = {traj.duration / best:.0f}x real time")
        for batch in (4, 8):
            twin = Twin(spec, TwinConfig(), seed=0)
            per = float("inf")
            for _ in range(2):
                t0 = time.perf_counter()
                twin.run_batch(traj, [payload_link(0.5 * (k + 1)) for k in range(batch)], list(range(batch)))
                per = min(per, (time.perf_counter() - t0) / batch)
            print(f"{name}, all effects on, batch of {batch} runs in lockstep: {per:.3f} s per run = "
                  f"{traj.duration / per:.0f}x real time per core")


if __name__ == "__main__":
    main()
