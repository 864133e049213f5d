"""Make the excitation designs the protocols use, and store them in the package.

The design search (SLSQP on the condition number) is chaotic: a change of 1e-13 in its
objective ends in another design, and another CPU's BLAS or vector maths gives such a change.
The stored designs make a protocol's dataset the same on every machine.

    .venv/bin/python scripts/store_designs.py                # make and store every design (a few minutes)
    .venv/bin/python scripts/store_designs.py --check [--robots ur5]  # the store against this machine's search
    .venv/bin/python scripts/store_designs.py --sensitivity  # what a 1e-13 change of the objective does
"""

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

import payloadid.excitation.design as design
from payloadid.dynamics.model import Dynamics
from payloadid.robots import get_robot
from payloadid.sim.protocols import design_config, stored_design_configs


def _design(args):
    robot, cfg = args
    dyn = Dynamics(get_robot(robot))
    res = design.design_excitation(dyn, cfg, stored=False)
    return design.design_key(dyn, cfg), design.design_entry(dyn, cfg, res)


def _coefficients(q0, a, b) -> np.ndarray:
    return np.concatenate([np.ravel(q0), np.ravel(a), np.ravel(b)])


def sensitivity(robot: str = "ur5") -> None:
    dyn = Dynamics(get_robot(robot))
    cfg = design_config(19.2)
    base = design.design_excitation(dyn, cfg, stored=False)
    cond = design._Problem.cond
    for rel in (1e-13, 1e-15):
        design._Problem.cond = lambda self, traj, rel=rel: cond(self, traj) * (1 + rel)
        try:
            other = design.design_excitation(dyn, cfg, stored=False)
        finally:
            design._Problem.cond = cond
        mine, theirs = (_coefficients(r.trajectory.q0, r.trajectory.a, r.trajectory.b) for r in (base, other))
        d = np.abs(theirs - mine).max()
        print(f"{robot}, the protocols' settings: condition number {base.cond:.4f}; with the objective times "
              f"(1 + {rel:g}): {other.cond:.4f}, largest coefficient change {d:.3g} rad "
              f"(largest coefficient {np.abs(mine).max():.3g} rad)")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--check", action="store_true", help="compare the store with this machine's own search")
    ap.add_argument("--sensitivity", action="store_true", help="a 1e-13 change of the objective, and its design")
    ap.add_argument("--robots", default=None, help="with --check: only these robots (comma-separated)")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    if a.sensitivity:
        return sensitivity()
    if a.robots and not a.check:
        ap.error("--robots goes with --check: the store holds every robot's designs")
    jobs = [j for j in stored_design_configs() if not a.robots or j[0] in a.robots.split(",")]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(a.workers) as ex:
        made = dict(ex.map(_design, jobs))
    took = time.perf_counter() - t0
    if a.check:
        stored = design._stored()
        flat = lambda e: _coefficients(e["q0"], e["a"], e["b"])  # noqa: E731
        same = sum(k in stored and np.array_equal(flat(stored[k]), flat(v)) for k, v in made.items())
        missing = sum(k not in stored for k in made)
        print(f"{len(made)} designs made here in {took:.0f} s: {same} the same as stored to the bit, "
              f"{len(made) - same - missing} different, {missing} not stored")
        return
    lines = ",\n".join(f"{json.dumps(k)}: {json.dumps(v)}" for k, v in sorted(made.items()))  # a design a line
    design.STORE.write_text(f'{{"version": {design.DESIGN_VERSION}, "designs": {{\n{lines}\n}}}}\n')
    print(f"stored {len(made)} designs in {took:.0f} s")


if __name__ == "__main__":
    main()
