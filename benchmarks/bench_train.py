"""The user's workflow of the neural issue, through the command line: `payloadid train` with
its defaults on a 27-run folder (9 loads 0-4 kg x 3 runs of the seed-2 trajectory, 19.2 s at
125 Hz, default UR5 twin), then `payloadid predict --json` on the 81 unseen loads of
`seed2-ur5-unseen` (the same twin and seed, as in bench_neural.py: a protocol's seed
also draws its trajectory); TS calibrated on the folder's unloaded and 2 kg runs on the same runs.

With `--member NAME` the same workflow on a member of the model-mismatch suite
(payloadid.sim.suite: its robot, twin settings, log rate, rests and seed, its excitation):
9 loads at 0-80 % of the robot's rated payload x 3 runs to train on, 16 unseen loads
between them (2.5-77.5 %) to test, all at the seed-2 protocol's centre of mass and numbered
in time order (so joints warm across them); TS calibrated on the folder's first unloaded
run and its 40 % run (the suite's reference). The network is trained on that member's own
runs: the "train and test on the same member" case.

    .venv/bin/python benchmarks/bench_train.py [--reps 3] [--model physics_fno] [--seed S] [--keep DIR] [--train-arg=--lr=1e-12 ...]
    .venv/bin/python benchmarks/bench_train.py --member ur10e-temp-between [--seed S] [--keep DIR]

Prints the wall time of `train` (the target: <= 10 min on 2 cores) and, for the network and
TS, RMSE, MAE, largest relative error (loads >= 0.5 kg), the coverage of the stated 2 std, the
median stated std and the RMS of the errors in stated std.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from payloadid.errors import PayloadIDError
from payloadid.evaluation.metrics import load_metrics
from payloadid.identification import TorqueSolution, calibrate
from payloadid.recording.dataset import Dataset
from payloadid.robots import get_robot
from payloadid.recording.dataset import index_row, write_index
from payloadid.sim import PROTOCOLS, simulate
from payloadid.sim.suite import MEMBERS, REFERENCE_FRACTION, excitation
from payloadid.sim.twin import Twin, WithRest, payload_link

TRAIN_FRACTIONS = tuple(np.round(np.arange(9) * 0.1, 3))  # of the rated payload, --member
TEST_FRACTIONS = tuple(np.round(0.025 + 0.05 * np.arange(16), 4))
BATCH = 8  # runs stepped together


def member_folders(name: str, reps: int, train_dir: Path, test_dir: Path) -> float:
    """A suite member's training and test folders (see the module's text); returns the
    reference mass TS calibrates on (kg)."""
    m = MEMBERS[name]
    spec = get_robot(m.robot)
    twin = Twin(spec, m.twin_config(), seed=m.seed)
    traj = excitation(m.robot, 19.2, 60)
    com = PROTOCOLS["seed2-ur5"].com
    rated = spec.rated_payload
    jobs = [(train_dir, f * rated, r) for r in range(reps) for f in TRAIN_FRACTIONS]
    jobs += [(test_dir, f * rated, 0) for f in TEST_FRACTIONS]
    rows: dict[Path, list] = {train_dir: [], test_dir: []}
    for k0 in range(0, len(jobs), BATCH):
        group: dict[float, list] = {}  # runs of one rest step together (one trajectory)
        for k in range(k0, min(k0 + BATCH, len(jobs))):
            folder, mass, _ = jobs[k]
            rest = m.rests[2] if folder == test_dir else m.rests[0] if mass == 0 else m.rests[1]
            group.setdefault(rest, []).append(k)
        for rest, ks in group.items():
            tr = WithRest(traj, rest, m.phase) if rest > 0 or m.phase else traj
            recs = twin.run_batch(tr, [payload_link(jobs[k][1], com) if jobs[k][1] > 0 else None for k in ks], ks,
                                  rate=m.rate, scenario=f"member/{name}")
            for k, rec in zip(ks, recs):
                folder, mass, rep = jobs[k]
                folder.mkdir(parents=True, exist_ok=True)
                f = f"{m.robot}_m{mass:07.3f}_r{rep:03d}.parquet"
                rec.write_parquet(folder / f)
                rows[folder].append(index_row(f, rec))
    for folder, r in rows.items():
        write_index(folder, r, {"protocol": f"member/{name}", "member": name})
    return round(REFERENCE_FRACTION * rated, 3)

CLI = [sys.executable, "-m", "payloadid.cli"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=3, help="runs of each of the 9 training loads")
    ap.add_argument("--model", default=None, help="train --model (default: train's own default)")
    ap.add_argument("--keep", default=None, help="folder to keep the data and the checkpoint in")
    ap.add_argument("--seed", type=int, default=None, help="train --seed (default: train's own default)")
    ap.add_argument("--member", default=None, help="a suite member's twin instead of the default UR5 one")
    ap.add_argument("--train-arg", action="append", default=[],
                    help="one more argument for train, as --train-arg=--lr=1e-12 (repeatable)")
    a = ap.parse_args(argv)
    root = Path(a.keep) if a.keep else Path(tempfile.mkdtemp())
    train_dir, test_dir, model = root / "train", root / "test", root / "model.pt"
    t0 = time.perf_counter()
    if a.member:
        if a.member not in MEMBERS:
            raise SystemExit(f"unknown --member {a.member}; known: {', '.join(MEMBERS)}")
        robot = MEMBERS[a.member].robot
        ref_mass = round(REFERENCE_FRACTION * get_robot(robot).rated_payload, 3)
        if not (test_dir / "index.parquet").is_file():  # kept (--keep) from an earlier run
            member_folders(a.member, a.reps, train_dir, test_dir)
    else:
        robot, ref_mass = "ur5", 2.0
        for proto, folder, seed in ((replace(PROTOCOLS["seed2-ur5"], repetitions=a.reps), train_dir, 0),
                                    (PROTOCOLS["seed2-ur5-unseen"], test_dir, 0)):  # a seed is a trajectory
            if not (folder / "index.parquet").is_file():  # kept (--keep) from an earlier run
                simulate(proto, folder, seed=seed, workers=2)
    n_test = len(Dataset(test_dir))
    print(f"data: {a.reps * 9} training runs, {n_test} unseen-load runs ({time.perf_counter() - t0:.0f} s)")
    cmd = [*CLI, "train", "--robot", robot, "--data", str(train_dir), "--out", str(model)]
    if a.model:
        cmd += ["--model", a.model]
    if a.seed is not None:
        cmd += ["--seed", str(a.seed)]
    cmd += a.train_arg
    t1 = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True)
    train_s = time.perf_counter() - t1
    if done.returncode:
        raise SystemExit(f"train failed: {done.stderr.strip() or done.stdout.strip()}")
    print(" ".join(done.stdout.split()[-60:]))  # train's summary lines
    print(f"train: {train_s:.0f} s wall ({train_s / 60:.1f} min; target <= 10 min)", flush=True)
    test = Dataset(test_dir)
    files = [test_dir / f for f in test.index["file"]]
    truth = np.nan_to_num(test.index["mass"].to_numpy(float))
    t2 = time.perf_counter()
    out = subprocess.run([*CLI, "predict", "--model", str(model), "--json", *map(str, files)],
                         capture_output=True, text=True, check=True)
    predict_s = time.perf_counter() - t2
    rows = [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]
    by_file = {Path(r["file"]).name: r for r in rows}
    est = np.array([by_file[f.name]["mass_kg"] for f in files])
    std = np.array([by_file[f.name]["mass_std_kg"] for f in files])
    net = load_metrics(est, std, truth)
    spec = get_robot(robot)
    tr = Dataset(train_dir)
    m_tr = np.nan_to_num(tr.index["mass"].to_numpy(float))
    run = tr.index["run"].to_numpy()
    first = lambda k: int(k[np.argmin(run[k])])  # noqa: E731  (the earliest run of those)
    u = tr.load(tr.index["file"][first(np.flatnonzero(m_tr == m_tr.min()))])
    ref = first(np.flatnonzero(np.abs(m_tr - ref_mass) < 1e-6))
    cal = calibrate(spec, u, tr.load(tr.index["file"][ref]), float(m_tr[ref]))
    ts_est, ts_std = [], []
    for f in test.index["file"]:
        try:
            e = TorqueSolution(spec, calibration=cal).fit(test.load(f), u)
            ts_est.append(e.mass_)
            ts_std.append(e.mass_std_)
        except PayloadIDError:  # a run no heavier than the unloaded one: nothing carried
            ts_est.append(0.0)
            ts_std.append(0.0)
    ts = load_metrics(np.array(ts_est), np.array(ts_std), truth)
    print(f"predict of {len(files)} runs: {predict_s:.0f} s wall (one process, start-up included)")
    print(f"{'method':28s} {'RMSE g':>7s} {'MAE g':>7s} {'max rel %':>9s} {'cover':>6s} {'std g':>7s} {'RMS z':>6s}")
    how = " ".join(a.train_arg) or "train defaults"
    for label, m, e, s in ((f"{rows[0]['model']} ({how})", net, est, std),
                           ("TS (calibrated)", ts, np.array(ts_est), np.array(ts_std))):
        ok = s > 0  # a refused run states no std
        z = (e[ok] - truth[ok]) / s[ok]  # the error in the stated std: about 1 RMS where the std is sized
        print(f"{label:28s} {m['rmse_g']:7.2f} {m['mae_g']:7.2f} {m['max_rel_pct']:9.2f} {m['coverage_2std']:6.0%} "
              f"{np.median(s[ok]) * 1e3:7.1f} {np.sqrt(np.mean(z ** 2)):6.2f}")


if __name__ == "__main__":
    main()
