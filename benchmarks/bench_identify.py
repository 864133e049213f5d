"""Classical identification benchmarks: accuracy on the twin (seed2-ur5 protocol) per
method and load against the Cramer-Rao bound, speed, and the real UR10e pair.

Run: .venv/bin/python benchmarks/bench_identify.py [--real PATH_TO_ur10e_FOLDER] [--timing-only N]
Prints Markdown; docs/BENCHMARKS.md quotes its output.
"""

import argparse
import contextlib
import io
import multiprocessing as mp
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from payloadid.identification import METHODS, GlobalParameters, ParameterDifference, TorqueSolution, calibrate
from payloadid.identification.crlb import crlb_difference, twin_noise
from payloadid.recording import Dataset, read_recording
from payloadid.robots import get_robot
from payloadid.robots.spec import Link
from payloadid.sim import PROTOCOLS, TwinConfig, simulate
from payloadid.signal import split_halves

PUBLISHED_GAINS = [10.0, 10.6956, 8.4566, 9.0029, 9.48, 10.1232]  # UR10E_parameters.txt beside the data


def pick(ds, mass, rep):
    idx = ds.index
    rows = idx[idx["mass"].isna()] if mass == 0 else idx[idx["mass"] == mass]
    return ds.load(sorted(rows["file"])[rep])


def twin_dataset(cfg, seed, folder):
    simulate(PROTOCOLS["seed2-ur5"], folder, seed=seed, cfg=cfg)
    return Dataset(folder)


def true_spec(spec, rec):
    return spec.with_links([Link(l.name, t["mass"], tuple(t["com"]), tuple(t["inertia"]))
                            for l, t in zip(spec.links, rec.meta["true_links"])])


def ideal_table(folder):
    spec = get_robot("ur5")
    ds = twin_dataset(TwinConfig.ideal().with_(perturbation=0.03), 3, folder)
    u = pick(ds, 0, 0)
    worst = {m: [0.0, 0.0] for m in ("ts", "gp", "pd")}
    for m in sorted(ds.index["mass"].dropna().unique()):
        lo = pick(ds, m, 1)
        truth = lo.meta["payload"]
        exact = spec.torque_per_amp()  # the ideal twin's drive is the nominal one
        for est in (TorqueSolution(spec, gains=exact), GlobalParameters(spec, reference=true_spec(spec, u), gains=exact),
                    ParameterDifference(spec, gains=exact)):
            est.fit(lo, u)
            w = worst[est.method]
            w[0] = max(w[0], abs(est.mass_ - truth["mass"]))
            w[1] = max(w[1], float(np.max(np.abs(est.com_ - truth["com"]))))
    print("### Ideal twin, seed2-ur5 (links 3 % off, every other effect off), loads 0.5-4 kg\n")
    print("| method | worst mass error | worst COM error |\n| --- | --- | --- |")
    for k, (em, ec) in worst.items():
        extra = " (given the true links)" if k == "gp" else ""
        print(f"| {k.upper()}{extra} | {em * 1e3:.4f} g | {ec * 1e3:.4f} mm |")
    print()


def default_table(folder):
    spec = get_robot("ur5")
    cfg = TwinConfig()
    ds = twin_dataset(cfg, 0, folder)
    u0, u1 = pick(ds, 0, 0), pick(ds, 0, 1)
    cal = calibrate(spec, u0, pick(ds, 1.0, 0), 1.0)
    noise, rho = twin_noise(cfg.to_dict(), spec.dof)
    loads = sorted(ds.index["mass"].dropna().unique())
    print("### Default effects, seed2-ur5, seed 0: error +- standard error (g); CRLB of the mass (g)\n")
    print("Unloaded run 0 vs loaded run 1 of each load; calibration on the 1.0 kg run 0 pair. "
          "GP compares with the nominal model.\n")
    print("| load kg | TS nominal | TS calibrated | PD nominal | PD calibrated | GP nominal | GP calibrated | CRLB |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    sq = {}
    consistent = 0
    total = 0
    for m in loads:
        lo = pick(ds, m, 1)
        cells = []
        cols = None
        for name in ("ts", "pd", "gp"):
            for label, c in (("nominal", None), ("calibrated", cal)):
                est = METHODS[name](spec, calibration=c).fit(lo, u0)
                err = est.mass_ - m
                sq.setdefault((name, label), []).append(err**2)
                cells.append(f"{err * 1e3:+.1f} +- {est.mass_std_ * 1e3:.1f}")
                total += 1
                consistent += int(est.physical_)
                if name == "ts":
                    cols = est.identified_
        bound = np.sqrt(crlb_difference(spec, lo, noise, spec.torque_per_amp(), cols=cols, unloaded=u0, ar1=rho)[0, 0])
        print(f"| {m:.1f} | " + " | ".join(cells) + f" | {bound * 1e3:.2f} |")
    print("| RMSE | " + " | ".join(f"{np.sqrt(np.mean(sq[(n, l)])) * 1e3:.1f}" for n in ("ts", "pd", "gp")
                                   for l in ("nominal", "calibrated")) + " | |")
    print(f"\nPhysically consistent (pseudo-inertia positive definite) in {consistent} of {total} estimates.\n")
    return u1, pick(ds, 2.0, 1), spec


def dynamic_table(folder):
    """Seed 1 Table 6 scenarios on the KR20 twin: TS with and without a reference-mass calibration."""
    spec = get_robot("kuka_kr20")
    simulate(PROTOCOLS["seed1-dynamic"], folder, seed=0)
    ds = Dataset(folder)
    print("### Dynamic scenarios (seed1-dynamic, KR20 twin, default effects, seed 0): TS relative mass error\n")
    print("Calibrated on the 5 kg pair of repetition 0; identified on repetition 1 (its own unloaded run).\n")
    print("| scenario | load kg | nominal gains | calibrated | std (calibrated) |\n| --- | --- | --- | --- | --- |")
    for sc in ("picking", "welding", "polishing"):
        f = lambda m, r: ds.load(f"kuka_kr20_{sc}_m{m:07.3f}_r{r:03d}.parquet")  # noqa: E731
        cal = calibrate(spec, f(0, 0), f(5, 0), 5.0)
        for m in (5.0, 10.0, 15.0, 20.0):
            u, lo = f(0, 1), f(m, 1)
            raw = TorqueSolution(spec).fit(lo, u)
            fixed = TorqueSolution(spec, calibration=cal).fit(lo, u)
            print(f"| {sc} | {m:g} | {100 * (raw.mass_ / m - 1):+.2f} % | {100 * (fixed.mass_ / m - 1):+.2f} % | "
                  f"{100 * fixed.mass_std_ / m:.2f} % |")
    print()


def timing(u, lo, spec):
    from payloadid.identification.design import dynamics_for

    print("### In-process time of one identification (20 s pair, 2400 samples per run at 125 Hz)\n")
    print("| method | median ms | min ms |\n| --- | --- | --- |")
    res = {}
    variants = [(name.upper(), cls(spec)) for name, cls in METHODS.items()]
    variants += [("TS, nuisance fixed (no model choice), least-squares std only",
                  TorqueSolution(spec, nuisance="none", uncertainty=False))]
    for label, est in variants:
        est.fit(lo, u)  # warm caches (base parameters)
        times = []
        for _ in range(20):
            t0 = time.perf_counter()
            est.fit(lo, u)
            times.append(time.perf_counter() - t0)
        res[label] = statistics.median(times)
        print(f"| {label} | {res[label] * 1e3:.1f} | {min(times) * 1e3:.1f} |")
    dyn = dynamics_for(spec)
    q, qd, qdd = lo["q"], lo["qd"], lo["q"] * 0
    ts, fixed_est = TorqueSolution(spec), variants[-1][1]
    t_ts, t_fixed, t_floor = [], [], []
    for _ in range(20):  # interleaved, so that the ratios see the same machine
        for est, out in ((ts, t_ts), (fixed_est, t_fixed)):
            t0 = time.perf_counter()
            est.fit(lo, u)
            out.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        dyn.payload_regressor(q, qd, qdd)
        t_floor.append(time.perf_counter() - t0)
    floor = statistics.median(t_floor)
    r_floor = statistics.median(a / b for a, b in zip(t_ts, t_floor))
    r_fixed = statistics.median(a / b for a, b in zip(t_ts, t_fixed))
    print(f"\nOne Pinocchio payload-regressor pass over the {len(q)} samples of one run (the floor): "
          f"{floor * 1e3:.1f} ms. Measured in turn with it (20 rounds, median of the ratios): TS with the model "
          f"choice on is {r_floor:.2f}x the floor ({statistics.median(t_ts) * 1e3:.1f} ms) and {r_fixed:.2f}x TS "
          f"with the nuisance terms fixed ({statistics.median(t_fixed) * 1e3:.1f} ms).\n")
    print(f"Seed 2 reports < 2 ms per network identification and calls it 3000x faster than dynamics; "
          f"TS here takes {res['TS'] * 1e3:.1f} ms, {res['TS'] / 2e-3:.0f}x that 2 ms.\n")


def _burn(stop):
    """Another job on the machine: BLAS matrix products until stop is set."""
    a = np.random.default_rng(0).standard_normal((400, 400))
    while not stop.is_set():
        a = np.tanh(a @ a)


def threads_table(calls: dict, rounds: int, what: str = "method") -> None:
    """Print the median ms of each call with the threads as the process has them (its
    undecorated form) and on one thread (as decorated), in turn, on a quiet machine and beside
    two processes of BLAS products. calls: name -> (decorated call, undecorated call)."""
    print(f"| machine | {what} | threads as set | one thread | ratio |\n| --- | --- | --- | --- | --- |")
    for label in ("quiet", "busy (2 processes of BLAS products beside)"):
        stop, jobs = mp.Event(), []
        if label != "quiet":
            jobs = [mp.Process(target=_burn, args=(stop,), daemon=True) for _ in range(2)]
            for j in jobs:
                j.start()
            time.sleep(1.0)
        try:
            for name, (one, as_set) in calls.items():
                one()
                a, b = [], []
                for _ in range(rounds):
                    t0 = time.perf_counter()
                    as_set()
                    a.append(time.perf_counter() - t0)
                    t0 = time.perf_counter()
                    one()
                    b.append(time.perf_counter() - t0)
                ma, mb = statistics.median(a), statistics.median(b)
                print(f"| {label} | {name} | {ma * 1e3:.1f} | {mb * 1e3:.1f} | {ma / mb:.2f} |")
        finally:
            stop.set()
            for j in jobs:
                j.join()


def blas_threads(u, lo, spec):
    """Each classical fit with BLAS on one thread (what fit does) against the threads as the
    process has them (the fit undecorated), alternating, on a quiet machine and beside two
    processes of BLAS products (a busy one)."""
    print("### BLAS on one thread inside a fit, against the threads as set (median ms, 25 fits each)\n")
    ests = {name.upper(): cls(spec) for name, cls in METHODS.items()}
    threads_table({name: ((lambda e=e: e.fit(lo, u)), (lambda e=e: type(e).fit.__wrapped__(e, lo, u)))
                   for name, e in ests.items()}, 25)
    print()


def real(folder: Path, braking=None):
    """braking: calibrate's setting (None: its default)."""
    cal_kw = {} if braking is None else {"braking": braking}
    u = read_recording(folder / "ur-20_02_19_14harm50sec.csv")
    lo = read_recording(folder / "ur-20_02_19_14harm50secLoad.csv")
    truth = 2.805
    print("### Real UR10e pair (2.805 kg), ../shared/data/ur10e\n")
    print("| gains | method | identified on | mass kg | error | std kg | within 2 std |\n"
          "| --- | --- | --- | --- | --- | --- | --- |")
    row = lambda label, e, on: print(  # noqa: E731
        f"| {label} | {e.method.upper()} | {on} | {e.mass_:.4f} | {100 * (e.mass_ / truth - 1):+.2f} % | "
        f"{e.mass_std_:.4f} | {'yes' if abs(e.mass_ - truth) <= 2 * e.mass_std_ else 'no'} |")
    for label, kw in (("nominal (catalog)", {}), ("published beside the data (circular)", {"gains": PUBLISHED_GAINS})):
        for cls in (TorqueSolution, ParameterDifference):
            row(label, cls("ur10e", **kw).fit(lo, u), "whole pair")
    halves = split_halves(u, lo)
    cover: dict[str, list[bool]] = {}
    errs: dict[str, list[float]] = {}
    cals = [calibrate("ur10e", *halves[k], truth, **cal_kw) for k in (0, 1)]
    for k, c in enumerate(cals):
        print(f"Calibration on the {('first', 'second')[k]} half: " + "; ".join(n for n in c.notes if n.startswith("braking"))
              + "\n")
    for a, b, name in ((0, 1, "second half (calibrated on the first)"), (1, 0, "first half (calibrated on the second)")):
        for cls in (TorqueSolution, ParameterDifference):
            e = cls("ur10e", calibration=cals[a]).fit(halves[b][1], halves[b][0])
            row(f"calibrated, {truth} kg", e, name)
            cover.setdefault(cls.method, []).append(abs(e.mass_ - truth) <= 2 * e.mass_std_)
            errs.setdefault(cls.method, []).append(e.mass_ / truth - 1)
    others = sorted(p for p in folder.glob("ur-*.csv") if "14harm" not in p.name)
    print("\nPD does not need one trajectory: the loaded half against each of the other unloaded runs "
          "(other days, other excitations), calibrated on the other half of the pair:\n")
    print("| unloaded run | calibrated on first half, loaded second half | calibrated on second, loaded first |")
    print("| --- | --- | --- |")
    for p in others:
        other = read_recording(p)
        cells = []
        for a, b in ((0, 1), (1, 0)):
            e = ParameterDifference("ur10e", calibration=cals[a]).fit(halves[b][1], other)
            ok = abs(e.mass_ - truth) <= 2 * e.mass_std_
            cover.setdefault("pd, other days", []).append(ok)
            errs.setdefault("pd, other days", []).append(e.mass_ / truth - 1)
            cells.append(f"{e.mass_:.3f} kg ({100 * (e.mass_ / truth - 1):+.1f} %, std {e.mass_std_:.3f}"
                         f"{'' if ok else ', outside 2 std'})")
        print(f"| {p.name} | " + " | ".join(cells) + " |")
    print("\nCoverage of the stated std on the real cross-validation (share with |error| <= 2 std):\n")
    print("| estimates | n | RMS error | coverage |\n| --- | --- | --- | --- |")
    for k in cover:
        print(f"| {k.upper() if ',' not in k else 'PD against other days'} | {len(cover[k])} | "
              f"{100 * np.sqrt(np.mean(np.square(errs[k]))):.2f} % | {np.mean(cover[k]):.0%} |")
    allc = [c for v in cover.values() for c in v]
    print(f"| all | {len(allc)} | | {np.mean(allc):.0%} |")
    cal = calibrate("ur10e", u, lo, truth, **cal_kw)
    if cal.braking_ratio is not None:
        print("\nBraking ratios calibrated on the whole pair: " + ", ".join(f"{x:.3f}" for x in cal.braking_ratio)
              + " (std " + ", ".join(f"{x:.3f}" for x in cal.braking_ratio_std) + ").")
    print("\nGain scales calibrated on the whole pair: " + ", ".join(f"{x:.3f}" for x in cal.scales)
          + " (std " + ", ".join(f"{x:.3f}" for x in cal.scale_std) + "; determined by the data: "
          + ", ".join(str(j + 1) for j, k in enumerate(cal.per_joint) if k) + f"; nuisance {cal.nuisance})"
          + "; as N.m/A: " + ", ".join(f"{x:.3f}" for x in cal.gains)
          + "; published: " + ", ".join(f"{x:.3f}" for x in PUBLISHED_GAINS) + ".")
    point = calibrate("ur10e", u, lo, truth, inertia="point", nuisance="none")
    nominal = get_robot("ur10e").torque_per_amp()
    print("Published / nominal: " + ", ".join(f"{x:.3f}" for x in np.array(PUBLISHED_GAINS) / nominal)
          + "; scales if the payload were a point mass at the flange origin (no torque-dependent friction): "
          + ", ".join(f"{x:.3f}" for x in point.scales) + ".")
    com = TorqueSolution("ur10e", calibration=cal).fit(lo, u).com_
    print(f"Centre of mass (TS, calibrated): {', '.join(f'{x * 1e3:.1f}' for x in com)} mm in tool0, "
          f"{np.linalg.norm(com) * 1e3:.0f} mm from the flange origin.\n")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--real", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "data" / "ur10e")
    ap.add_argument("--real-only", action="store_true", help="only the real UR10e section")
    ap.add_argument("--timing-only", type=int, metavar="N", help="only the timing table, N times one after the other")
    ap.add_argument("--braking", default=None, type=lambda v: v if v == "auto" else v == "true",
                    help="the real section's calibrations fit the braking ratios: true, false or auto (default: "
                         "calibrate's)")
    args = ap.parse_args()
    if args.real_only:
        return real(args.real, args.braking)
    if args.timing_only:
        with tempfile.TemporaryDirectory() as tmp, contextlib.redirect_stdout(io.StringIO()):
            u, lo, spec = default_table(Path(tmp) / "default")
        for _ in range(args.timing_only):
            timing(u, lo, spec)
        return
    with tempfile.TemporaryDirectory() as tmp:
        ideal_table(Path(tmp) / "ideal")
        u, lo, spec = default_table(Path(tmp) / "default")
        timing(u, lo, spec)
        blas_threads(u, lo, spec)
        dynamic_table(Path(tmp) / "dynamic")
    if args.real.is_dir():
        real(args.real, args.braking)
    else:
        print(f"(real UR10e folder {args.real} absent: skipped)")


if __name__ == "__main__":
    main()
