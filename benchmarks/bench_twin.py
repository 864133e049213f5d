"""Twin speed as a multiple of real time, one core: single runs and lockstep batches; last,
a UR10e twin with every real-arm effect on (a twin file from fit-twin with --twin, else
effects at representative levels: they change the cost, not its order).

Run: .venv/bin/python benchmarks/bench_twin.py [--twin twin.json]
"""

import argparse
import time

import numpy as np

from payloadid.dynamics import Dynamics
from payloadid.excitation import ExcitationConfig, design_excitation
from payloadid.robots import get_robot
from payloadid.sim import Twin, TwinConfig, payload_link, read_twin


def real_arm(spec) -> TwinConfig:
    """Every effect fit-twin sets, at levels of the order of a real UR's."""
    rated, n = spec.limits()["effort"], spec.dof
    return TwinConfig(coulomb_nm=tuple(0.04 * rated), viscous_nms=tuple(0.05 * rated), load_friction_joints=(0.05,) * n,
                      friction_spread=0.1, stick=True, pd_integral=5.0, noise_rest=(0.05,) * n, noise_moving=(0.15,) * n,
                      noise_ar1_joints=(0.6,) * n, ripple_nm=((0.1, -0.1, 0.3, 0.2),) * n, gain_scales=(1.15,) * n,
                      controller_gain_scales=(1.15,) * n, target_coulomb_nm=tuple(0.05 * rated),
                      target_viscous_nms=tuple(0.05 * rated), clock_period=0.0107, clock_tick=0.002, log_decimals=4,
                      temperature_drift=False, efficiency_braking=None)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--twin", help="a twin file from payloadid fit-twin (UR10e)")
    args = ap.parse_args()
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

    spec = get_robot("ur10e")
    cfg = read_twin(args.twin)[1] if args.twin else real_arm(spec)
    traj = design_excitation(Dynamics(spec), ExcitationConfig(maxiter=10)).trajectory
    twin = Twin(spec, cfg, seed=0)
    what = f"twin file {args.twin}" if args.twin else "every real-arm effect on"
    t0 = time.perf_counter()
    twin.run(traj, payload_link(2.0), run=0)
    one = time.perf_counter() - t0
    t0 = time.perf_counter()
    twin.run_batch(traj, [payload_link(0.5 * (k + 1)) for k in range(8)], list(range(8)))
    per = (time.perf_counter() - t0) / 8
    print(f"ur10e ({twin.control_rate:g} Hz control), {what}: {traj.duration:.1f} s simulated in {one:.3f} s = "
          f"{traj.duration / one:.0f}x real time; batch of 8: {per:.3f} s per run = {traj.duration / per:.0f}x "
          f"real time per core ({np.mean(np.diff(twin.run(traj, None).t)) * 1e3:.2f} ms mean log step)")


if __name__ == "__main__":
    main()
