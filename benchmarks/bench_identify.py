"""Classical identification benchmarks: accuracy on the twin (seed2-ur5 protocol) per
method and load against the Cramer-Rao bound, speed, and the real UR10e pair.

Run: .venv/bin/python benchmarks/bench_identify.py [--real PATH_TO_ur10e_FOLDER]
Prints Markdown; docs/BENCHMARKS.md quotes its output.
"""

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from payloadid.identification import METHODS, GlobalParameters, ParameterDifference, TorqueSolution, calibrate
from payloadid.identification.crlb import crlb_difference, twin_current_std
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
        for est in (TorqueSolution(spec), GlobalParameters(spec, reference=true_spec(spec, u)), ParameterDifference(spec)):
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
    noise = twin_current_std(cfg.to_dict())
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
        bound = np.sqrt(crlb_difference(spec, lo, noise, spec.torque_per_amp(), cols=cols, unloaded=u0)[0, 0])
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
    print("### In-process time of one identification (20 s pair, 2400 samples per run at 125 Hz)\n")
    print("| method | median ms | min ms |\n| --- | --- | --- |")
    res = {}
    for name, cls in METHODS.items():
        est = cls(spec)
        est.fit(lo, u)  # warm caches (base parameters)
        times = []
        for _ in range(20):
            t0 = time.perf_counter()
            est.fit(lo, u)
            times.append(time.perf_counter() - t0)
        res[name] = statistics.median(times)
        print(f"| {name.upper()} | {res[name] * 1e3:.1f} | {min(times) * 1e3:.1f} |")
    print(f"\nSeed 2 reports < 2 ms per network identification and calls it 3000x faster than dynamics; "
          f"TS here takes {res['ts'] * 1e3:.1f} ms, {res['ts'] / 2e-3:.0f}x that 2 ms.\n")


def real(folder: Path):
    u = read_recording(folder / "ur-20_02_19_14harm50sec.csv")
    lo = read_recording(folder / "ur-20_02_19_14harm50secLoad.csv")
    truth = 2.805
    print("### Real UR10e pair (2.805 kg), ../shared/data/ur10e\n")
    print("| gains | method | identified on | mass kg | error | std kg |\n| --- | --- | --- | --- | --- | --- |")
    for label, kw in (("nominal (catalog)", {}), ("published beside the data", {"gains": PUBLISHED_GAINS})):
        for cls in (TorqueSolution, ParameterDifference):
            e = cls("ur10e", **kw).fit(lo, u)
            print(f"| {label} | {cls.method.upper()} | whole pair | {e.mass_:.4f} | {100 * (e.mass_ / truth - 1):+.2f} % "
                  f"| {e.mass_std_:.4f} |")
    halves = split_halves(u, lo)
    for a, b, name in ((0, 1, "second half (calibrated on the first)"), (1, 0, "first half (calibrated on the second)")):
        cal = calibrate("ur10e", *halves[a], truth)
        for cls in (TorqueSolution, ParameterDifference):
            e = cls("ur10e", calibration=cal).fit(halves[b][1], halves[b][0])
            print(f"| calibrated, {truth} kg | {cls.method.upper()} | {name} | {e.mass_:.4f} | "
                  f"{100 * (e.mass_ / truth - 1):+.2f} % | {e.mass_std_:.4f} |")
    others = sorted(p for p in folder.glob("ur-*.csv") if "14harm" not in p.name)
    print("\nPD does not need one trajectory: the loaded half against each of the other unloaded runs "
          "(other days, other excitations), calibrated on the other half of the pair:\n")
    print("| unloaded run | calibrated on first half, loaded second half | calibrated on second, loaded first |")
    print("| --- | --- | --- |")
    cals = [calibrate("ur10e", *halves[k], truth) for k in (0, 1)]
    for p in others:
        other = read_recording(p)
        cells = []
        for a, b in ((0, 1), (1, 0)):
            e = ParameterDifference("ur10e", calibration=cals[a]).fit(halves[b][1], other)
            cells.append(f"{e.mass_:.3f} kg ({100 * (e.mass_ / truth - 1):+.1f} %, std {e.mass_std_:.3f})")
        print(f"| {p.name} | " + " | ".join(cells) + " |")
    cal = calibrate("ur10e", u, lo, truth)
    print("\nGain scales calibrated on the whole pair: " + ", ".join(f"{x:.3f}" for x in cal.scales)
          + "; as N.m/A: " + ", ".join(f"{x:.3f}" for x in cal.gains)
          + "; published: " + ", ".join(f"{x:.3f}" for x in PUBLISHED_GAINS) + ".")
    # a point-mass tool has no torque-dependent friction term either
    point = calibrate("ur10e", u, lo, truth, inertia="point", per_joint_tol=1.0, load_friction=False)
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
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        ideal_table(Path(tmp) / "ideal")
        u, lo, spec = default_table(Path(tmp) / "default")
        timing(u, lo, spec)
        dynamic_table(Path(tmp) / "dynamic")
    if args.real.is_dir():
        real(args.real)
    else:
        print(f"(real UR10e folder {args.real} absent: skipped)")


if __name__ == "__main__":
    main()
