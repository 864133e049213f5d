"""The model-mismatch suite (payloadid.sim.suite): every member calibrated once on its
reference mass, then its four unknown payloads identified, per method and setting.

    .venv/bin/python benchmarks/bench_robust.py [--members N] [--workers 2] [--json out.json]
    .venv/bin/python benchmarks/bench_robust.py --twin twin.json --members 0   # only members around a fitted twin
    .venv/bin/python benchmarks/bench_robust.py --only ur10e-temp-between --with '{"temperature_drift": false}'

Prints, per setting: the worst and RMS mass error, the share within max(0.5 %, 5 g), the
coverage of the stated interval (share with |error| <= 2 std), the median stated std and
the COM error; then the default's errors member by member.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from payloadid.errors import PayloadIDError
from payloadid.identification import GlobalParameters, ParameterDifference, TorqueSolution, calibrate
from payloadid.identification.choice import candidate_name
from payloadid.identification.crlb import crlb_difference, twin_noise
from payloadid.robots import get_robot
from payloadid.sim import read_twin
from payloadid.sim.suite import SUITE, members_around, run_member

# name: (estimator class, its settings, calibration settings)
SETTINGS = {
    "TS (default)": (TorqueSolution, {}, {}),
    "TS ols": (TorqueSolution, {"weighting": "ols"}, {}),
    "TS nuisance none": (TorqueSolution, {"nuisance": "none"}, {"nuisance": "none"}),
    "TS nuisance load": (TorqueSolution, {"nuisance": "load"}, {"nuisance": "load"}),
    "TS nuisance offset": (TorqueSolution, {"nuisance": "offset"}, {"nuisance": "offset"}),
    "TS nuisance offset+load": (TorqueSolution, {"nuisance": "offset+load"}, {"nuisance": "offset+load"}),
    "TS least-squares std only": (TorqueSolution, {"uncertainty": False}, {}),
    "TS friction change 0": (TorqueSolution, {"friction_change": 0.0}, {"friction_change": 0.0}),
    "TS friction change 0.0025": (TorqueSolution, {"friction_change": 0.0025}, {"friction_change": 0.0025}),
    "TS friction change 0.01": (TorqueSolution, {"friction_change": 0.01}, {"friction_change": 0.01}),
    "TS braking ratio always": (TorqueSolution, {}, {"braking": True}),
    "TS one torque per ampere": (TorqueSolution, {}, {"braking": False}),
    "PD": (ParameterDifference, {}, {}),
    "PD one torque per ampere": (ParameterDifference, {}, {"braking": False}),
    "GP (nominal model)": (GlobalParameters, {}, {}),
}


def member_rows(name_and_index):
    """Run one member and identify its unknowns with every setting: one row per (setting, payload)."""
    m, settings = name_and_index
    t0 = time.perf_counter()
    runs = run_member(m)
    sim_s = time.perf_counter() - t0
    spec = get_robot(m.robot)
    # The Cramer-Rao bound on each unknown's mass, with the member's noise: mass and COM, and
    # only the fewest nuisance terms TS fits (Coulomb and viscous differences), as if the
    # torque-dependent friction were known: no estimator that must find it can do better.
    bounds = []
    for rec in runs.unknown:
        noise, rho = twin_noise(rec.meta["twin"], spec.dof)
        bounds.append(float(np.sqrt(crlb_difference(spec, rec, noise, spec.torque_per_amp(), cols=[0, 1, 2, 3],
                                                    ar1=rho)[0, 0])))
    rows, cals = [], {}
    for label, (cls, kw, cal_kw) in settings.items():
        key = json.dumps(cal_kw, sort_keys=True)
        try:
            if key not in cals:
                cals[key] = calibrate(m.robot, runs.unloaded, runs.reference, runs.reference_mass, **cal_kw)
            cal = cals[key]
        except PayloadIDError as e:
            rows.append({"member": m.name, "setting": label, "error": f"calibration: {e}"})
            continue
        for rec, mass, com, bound in zip(runs.unknown, runs.masses, runs.coms, bounds):
            try:
                est = cls(m.robot, calibration=cal, **kw).fit(rec, runs.unloaded)
            except PayloadIDError as e:
                rows.append({"member": m.name, "setting": label, "mass": mass, "error": str(e)})
                continue
            row = {"member": m.name, "setting": label, "mass": mass, "estimate": est.mass_, "std": est.mass_std_,
                   "crlb": bound,
                   "com_error_mm": float(np.linalg.norm(est.com_ - np.array(com)) * 1e3),
                   "fit_ms": est.fit_time_s_ * 1e3, "sim_s": sim_s}
            if isinstance(est, TorqueSolution):
                row["nuisance"] = est.choice_.chosen
                row["fit_ratio_max"] = max(est.goodness_["ratio"])
                row["unexplained"] = 1 - est.goodness_["explained_total"]
                row["std_parts"] = est.choice_.std_parts
                t = {c["nuisance"]: c for c in est.choice_.table}
                for load in (False, True):  # how much an offset lowers the held-out error, how far it moves the mass
                    without, with_ = t.get(candidate_name(False, load)), t.get(candidate_name(True, load))
                    if without and with_:
                        row["offset_gain"] = 1 - with_["cv_score"] / without["cv_score"]
                        row["offset_mass_shift"] = with_["mass_kg"] - without["mass_kg"]
                        break
            rows.append(row)
    return rows


def summary(rows, setting):
    ok = [r for r in rows if r["setting"] == setting and "estimate" in r]
    failed = sum(1 for r in rows if r["setting"] == setting and "error" in r)
    if not ok:
        return None
    err = np.array([r["estimate"] - r["mass"] for r in ok])
    mass = np.array([r["mass"] for r in ok])
    std = np.array([r["std"] for r in ok])
    rel = err / mass
    tol = np.maximum(0.005 * mass, 0.005)
    bound = 2 * np.array([r["crlb"] for r in ok])  # what an unbiased estimator holds to 95 % at best
    return {"n": len(ok), "failed": failed, "worst_pct": float(np.max(np.abs(rel)) * 100),
            "rms_pct": float(np.sqrt(np.mean(rel**2)) * 100), "within_tol": float(np.mean(np.abs(err) <= tol)),
            "tol_below_bound": float(np.mean(tol < bound)),
            "within_reach": float(np.mean(np.abs(err) <= np.maximum(tol, bound))),
            "coverage_2std": float(np.mean(np.abs(err) <= 2 * std)), "median_std_pct": float(np.median(std / mass) * 100),
            "com_rms_mm": float(np.sqrt(np.mean([r["com_error_mm"] ** 2 for r in ok]))),
            "median_fit_ms": float(np.median([r["fit_ms"] for r in ok]))}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--members", type=int, default=len(SUITE), help="only the first N members")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--settings", default="all", help="comma-separated setting names, or all")
    ap.add_argument("--only", default=None, help="comma-separated member names (instead of --members)")
    ap.add_argument("--json", default=None, help="write every row here")
    ap.add_argument("--twin", default=None, help="a twin file from payloadid fit-twin: add members drawn around it")
    ap.add_argument("--with", dest="changes", default=None,
                    help='twin settings changed in every member, as JSON (take an effect apart: \'{"friction": false}\')')
    a = ap.parse_args(argv)
    names = list(SETTINGS) if a.settings == "all" else a.settings.split(",")
    unknown = [k for k in names if k not in SETTINGS]
    if unknown:
        print(f"--settings: no setting named {', '.join(map(repr, unknown))}; the settings are "
              f"{', '.join(map(repr, SETTINGS))}.", file=sys.stderr)
        return 2
    settings = {k: SETTINGS[k] for k in names}
    t0 = time.perf_counter()
    ks = range(min(a.members, len(SUITE)))
    if a.only:
        ks = [k for k, m in enumerate(SUITE) if m.name in a.only.split(",")]
    members = [SUITE[k] for k in ks]
    if a.changes:
        try:
            changes = json.loads(a.changes)
            if not isinstance(changes, dict):
                raise ValueError("not a JSON object")
            members = [dataclasses.replace(m, config={**m.config, **changes}) for m in members]
        except (ValueError, PayloadIDError) as e:
            print(f"--with: {e}", file=sys.stderr)
            return 2
    if a.twin:
        try:
            robot, cfg, _ = read_twin(a.twin)
        except PayloadIDError as e:
            print(e, file=sys.stderr)
            return 2
        members += list(members_around(robot, cfg, label=f"{robot}-fitted"))
    jobs = [(m, settings) for m in members]
    rows = []
    with ProcessPoolExecutor(a.workers) as ex:
        for part in ex.map(member_rows, jobs):
            rows += part
    print(f"model-mismatch suite: {len(jobs)} members x 4 unknown payloads, calibrated on 40 % of the rated payload "
          f"({time.perf_counter() - t0:.0f} s)")
    print(f"{'setting':28s} {'n':>3s} {'fail':>4s} {'worst %':>8s} {'RMS %':>7s} {'in tol':>7s} {'reach':>6s} "
          f"{'cover':>6s} {'med std %':>9s} {'COM mm':>7s} {'fit ms':>7s}")
    for s in settings:
        r = summary(rows, s)
        if r is None:
            print(f"{s:28s} all failed")
            continue
        print(f"{s:28s} {r['n']:3d} {r['failed']:4d} {r['worst_pct']:8.3f} {r['rms_pct']:7.3f} {r['within_tol']:7.0%} "
              f"{r['within_reach']:6.0%} {r['coverage_2std']:6.0%} {r['median_std_pct']:9.3f} {r['com_rms_mm']:7.2f} "
              f"{r['median_fit_ms']:7.1f}")
    default = next(iter(settings))
    print(f"\n{default}, member by member (mass error % of each unknown; * outside 2 std; nuisance chosen; "
          f"2x the Cramer-Rao bound on the mass, g; offset: the most an offset lowers the held-out error over the "
          f"unknowns, and the most it moves the mass)")
    for m in members:
        mine = [r for r in rows if r["member"] == m.name and r["setting"] == default]
        cells = []
        for r in mine:
            if "estimate" not in r:
                cells.append("failed")
                continue
            e = r["estimate"] - r["mass"]
            cells.append(f"{e / r['mass'] * 100:+.2f}{'*' if abs(e) > 2 * r['std'] else ' '}")
        chosen = sorted({r.get("nuisance", "") for r in mine if "estimate" in r})
        unexpl = max((r.get("unexplained", 0) for r in mine if "estimate" in r), default=float("nan"))
        b2 = 2e3 * np.median([r["crlb"] for r in mine if "estimate" in r] or [np.nan])
        gain = max((r["offset_gain"] for r in mine if "offset_gain" in r), default=float("nan"))
        shift = max((abs(r["offset_mass_shift"]) for r in mine if "offset_mass_shift" in r), default=float("nan"))
        print(f"  {m.name:24s} {' '.join(f'{c:>8s}' for c in cells)}  {'/'.join(chosen):18s} unexplained {unexpl:.2%}"
              f"  2 CRLB {b2:5.1f} g  offset {gain:+4.0%} {shift * 1e3:5.1f} g")
    u = [r["unexplained"] for r in rows if r["setting"] == default and "unexplained" in r]
    if u:
        print(f"share of the torque difference the default's model leaves unexplained on these matching pairs: "
              f"median {np.median(u):.2%}, largest {max(u):.2%}")
    r = summary(rows, default)
    if r is not None:
        print(f"\"reach\": share within max(tolerance, 2x the bound). The tolerance max(0.5 %, 5 g) is below 2x the "
              f"Cramer-Rao bound for {r['tol_below_bound']:.0%} of the unknowns: there no unbiased estimator holds it "
              "to 95 % from one pair.")
    errors = [r for r in rows if "error" in r]
    for r in errors[:10]:
        print(f"failed: {r['member']} {r['setting']}: {r['error']}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
