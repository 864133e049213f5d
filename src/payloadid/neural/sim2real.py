"""Sim to real: a network trained only on a fitted twin of the user's robot, then asked about
a real run. The unloaded run's motion is fitted (a spline), the twin runs it carrying known
masses, the default network is trained on those runs with the signals the real log has, and
the real loaded run is predicted. Nothing is fitted to the loaded run."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from payloadid.errors import PayloadIDError
from payloadid.neural.config import SIM2REAL_COM_SPREAD, TrainConfig
from payloadid.neural.data import SIGNAL_SETS
from payloadid.neural.estimator import ESTIMATORS
from payloadid.recording.dataset import Dataset
from payloadid.recording.record import Recording
from payloadid.robots.spec import RobotSpec
from payloadid.sim.config import TwinConfig
from payloadid.sim.protocols import simulate_replay
from payloadid.sim.replay import trajectory_from


def sim2real(spec: RobotSpec, twin: TwinConfig, unloaded: Recording, loaded: Recording, masses, repetitions: int = 2,
             train: TrainConfig | None = None, gains=None, braking=None, workers: int | None = None, progress=None,
             folder=None, pair_unloaded: Recording | None = None,
             com_spread: float = SIM2REAL_COM_SPREAD) -> dict:
    """progress(stage, done, total). gains: torque per ampere to give the twin (a calibration's),
    else the twin file's; braking: the drive's braking ratios to give it (the calibration's,
    where it fitted them: its gains are then the driving torque per ampere, and the real
    UR10e's ratios, 1.04-1.25, are not the fitted twin's own 1.0; with the twin's, the real
    2.805 kg read 2.55 kg; docs/BENCHMARKS.md). pair_unloaded: the part of the real
    unloaded run that matches the loaded run (default: all of it); a model that takes the
    torque difference is given the real pair, not the twin's unloaded run. com_spread: the
    training runs' centres of mass drawn in a ball of this radius (m) around the default one
    (simulate_replay). Returns the prediction (as predict --json) with what was done."""
    train = train or TrainConfig()
    masses = [float(m) for m in masses]
    if len(set(masses)) < 2:
        raise PayloadIDError("sim2real needs at least two distinct training masses.")
    if gains is not None:
        twin = twin.with_(gain_scales=tuple(np.asarray(gains, float) / spec.torque_per_amp()))
    if braking is not None:
        twin = twin.with_(braking_ratios=tuple(float(x) for x in braking))
    have = [k for k in (9, 6, 3) if all(s in loaded.signals for s in SIGNAL_SETS[k])]
    if not have:
        raise PayloadIDError(f"{loaded.meta.get('source', 'the loaded run')} lacks q, qd or current.")
    signals = str(have[0]) if train.signals == "auto" else train.signals
    t0 = time.perf_counter()
    traj, fit = trajectory_from(unloaded)
    rate = 1.0 / float(np.median(np.diff(unloaded.t)))
    n = len(masses) * repetitions
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(folder) if folder is not None else Path(tmp) / "replay"
        done = [0]

        def sim_progress(k=1):
            done[0] += k
            if progress:
                progress("simulate", done[0], n)

        simulate_replay(spec.name, traj, masses, repetitions, out, cfg=twin, rate=rate, workers=workers,
                        progress=sim_progress, com_spread=com_spread)
        ds = Dataset(out)
        recs = [ds.load(f) for f in ds.index["file"]]
        ms = np.nan_to_num(ds.index["mass"].to_numpy(float))
    sim_s = time.perf_counter() - t0
    import importlib

    importlib.import_module("payloadid.neural.physics")  # physics_fno registers itself
    settings = {k: v for k, v in train.to_dict().items() if k != "model"}
    settings["signals"] = signals
    est = ESTIMATORS[train.model](robot=spec.name, **settings)
    est.fit(recs, ms, progress=(lambda e, tr, va: progress("train", e, train.epochs)) if progress else None)
    if gains is not None:  # the twin's drive is the calibration's: predict's drive check says so, not "calibrate"
        est.summary_["twin_drive"] = "calibration"
    res = est.predict([loaded], names=[loaded.meta.get("source")], unloaded=pair_unloaded or unloaded)[0]
    res.update(trajectory_fit_rms_rad=max(fit["position_rms_rad"]), simulated_runs=n, simulate_s=sim_s,
               train_s=est.summary_["train_time_s"], training_masses_kg=sorted(set(masses)), signals=list(est.signals_))
    res["estimator"] = est
    return res
