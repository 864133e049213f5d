"""The user's workflow of the neural issue, through the command line: `payloadid train` with
its defaults on a 27-run folder (9 loads 0-4 kg x 3 runs of the seed-2 trajectory, 19.2 s at
125 Hz, default UR5 twin), then `payloadid predict --json` on the 81 unseen loads of
`seed2-ur5-unseen` (the same twin and seed, as in bench_neural.py: a protocol's seed
also draws its trajectory); TS calibrated on the folder's unloaded and 2 kg runs on the same runs.

    .venv/bin/python benchmarks/bench_train.py [--reps 3] [--model physics_fno] [--seed S] [--keep DIR] [--train-arg=--lr=1e-12 ...]

Prints the wall time of `train` (the target: <= 10 min on 2 cores) and, for the network and
TS, RMSE, MAE, largest relative error (loads >= 0.5 kg) and the coverage of the stated 2 std.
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
from payloadid.sim import PROTOCOLS, simulate

CLI = [sys.executable, "-m", "payloadid.cli"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=3, help="runs of each of the 9 training loads")
    ap.add_argument("--model", default=None, help="train --model (default: train's own default)")
    ap.add_argument("--keep", default=None, help="folder to keep the data and the checkpoint in")
    ap.add_argument("--seed", type=int, default=None, help="train --seed (default: train's own default)")
    ap.add_argument("--train-arg", action="append", default=[],
                    help="one more argument for train, as --train-arg=--lr=1e-12 (repeatable)")
    a = ap.parse_args(argv)
    root = Path(a.keep) if a.keep else Path(tempfile.mkdtemp())
    train_dir, test_dir, model = root / "train", root / "test", root / "model.pt"
    t0 = time.perf_counter()
    for proto, folder, seed in ((replace(PROTOCOLS["seed2-ur5"], repetitions=a.reps), train_dir, 0),
                                (PROTOCOLS["seed2-ur5-unseen"], test_dir, 0)):  # a seed is a trajectory
        if not (folder / "index.parquet").is_file():  # kept (--keep) from an earlier run
            simulate(proto, folder, seed=seed, workers=2)
    print(f"data: {a.reps * 9} training runs, 81 unseen-load runs ({time.perf_counter() - t0:.0f} s)")
    cmd = [*CLI, "train", "--robot", "ur5", "--data", str(train_dir), "--out", str(model)]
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
    spec = get_robot("ur5")
    tr = Dataset(train_dir)
    m_tr = np.nan_to_num(tr.index["mass"].to_numpy(float))
    u = tr.load(tr.index["file"][int(np.argmin(m_tr))])
    cal = calibrate(spec, u, tr.load(tr.index["file"][int(np.argmin(np.abs(m_tr - 2.0)))]), 2.0)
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
    print(f"predict of 81 runs: {predict_s:.0f} s wall (one process, start-up included)")
    print(f"{'method':28s} {'RMSE g':>7s} {'MAE g':>7s} {'max rel %':>9s} {'cover':>6s}")
    how = " ".join(a.train_arg) or "train defaults"
    for label, m in ((f"{rows[0]['model']} ({how})", net), ("TS (calibrated)", ts)):
        print(f"{label:28s} {m['rmse_g']:7.1f} {m['mae_g']:7.1f} {m['max_rel_pct']:9.2f} {m['coverage_2std']:6.0%}")


if __name__ == "__main__":
    main()
