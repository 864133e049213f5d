"""Four ways to read a run's mass off physics_fno's least squares, on a folder that
`bench_train.py --member M --keep DIR` kept (its train/, test/ and model.pt): the mean of
the windows' own masses (each window with its own offset and Coulomb terms: the readout
before 5f4ada0); the windows' normal equations pooled after each window's own nuisance
terms are out; the windows' normal equations summed before anything is eliminated (one
offset and Coulomb term a joint for the run: what predict reads now); the whole run as one
window. Each is read through the line of the training runs' masses on it (fitted here, on
the same readout) and scored on the test runs; the network's correction is left out.

    .venv/bin/python benchmarks/bench_run_readout.py DIR [DIR ...]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from payloadid.neural.estimator import NeuralEstimator
from payloadid.neural.physics import PIVOT_FLOOR, PhysicsFNO, _channels_and_change, eliminate
from payloadid.recording.dataset import Dataset

READOUTS = ("windows' mean", "pooled, each window's nuisance", "normal equations summed", "whole run")


def readouts(est, rec) -> tuple[float, ...]:
    """The four least-squares masses of one run (kg, before any line)."""
    net = est.net_
    x = torch.from_numpy(est._run_windows(rec))  # (windows, channels, time)
    with torch.no_grad():
        g = net.joint_normal_equations(net.rows(x)) * (net.ridge * net.joint_w[:, None, None])  # (windows, dof, 7, 7)
        pooled = eliminate(eliminate(g, range(2)).sum(1).sum(0)[None], range(2, 5))[0]  # each window's own out first
        full, _ = _channels_and_change(est._dyn, est.gains_, est.unloaded_recording(), rec,
                                       float(est.reference_.rate), est.tracking_, est.braking_)
        whole = net.run_least_squares(torch.from_numpy(np.ascontiguousarray(full.T[None])))[0]
        run, windows = net.run_least_squares(x)
        return windows, float(pooled[-2, -1] / (pooled[-2, -2] + PIVOT_FLOOR)), run, whole


def folder(est, path: Path) -> tuple[np.ndarray, np.ndarray]:
    ds = Dataset(path)
    masses = np.nan_to_num(ds.index["mass"].to_numpy(float))
    return masses, np.array([readouts(est, ds.load(f)) for f in ds.index["file"]])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folders", nargs="+", help="folders bench_train.py --keep wrote")
    a = ap.parse_args()
    for root in map(Path, a.folders):
        if not all((root / p).exists() for p in ("model.pt", "train", "test")):
            raise SystemExit(f"{root}: not a folder bench_train.py --keep wrote (model.pt, train/, test/).")
        est = NeuralEstimator.load(root / "model.pt")
        if not isinstance(getattr(est, "net_", None), PhysicsFNO):
            raise SystemExit(f"{root / 'model.pt'} is not a physics_fno model: it has no least squares inside.")
        m_tr, r_tr = folder(est, root / "train")
        m_te, r_te = folder(est, root / "test")
        print(f"{root.name}: RMSE g of the {len(m_te)} test runs, each readout through its own line on the "
              f"{len(m_tr)} training runs")
        for k, name in enumerate(READOUTS):
            d, c = np.polyfit(m_tr, r_tr[:, k], 1)  # readout = c + d x mass, inverted
            rmse = np.sqrt(np.mean(((r_te[:, k] - c) / d - m_te) ** 2)) * 1e3
            print(f"  {name:32s} {rmse:7.1f}")


if __name__ == "__main__":
    main()
