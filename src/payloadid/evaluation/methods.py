"""Every identification method behind one call: fit on a training split (the networks) or
calibrate on its reference run (TS, GP, PD), then identify each run of the test splits."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch

from payloadid.errors import PayloadIDError
from payloadid.identification import METHODS, calibrate
from payloadid.neural import ESTIMATORS
from payloadid.recording import Recording
from payloadid.robots import get_robot
from payloadid.evaluation.metrics import load_metrics

CLASSICAL = tuple(METHODS)  # ts, gp, pd
LABELS = {"ts": "TS", "gp": "GP", "pd": "PD", "fcn": "FCN", "ffnn": "FFNN", "fno": "FNO", "fno_ffnn": "FNO_FFNN",
          "physics_fno": "physics_fno", "pinn": "PINN", "fada_fno": "FADA-FNO", "fada_fno_cnn": "FADA-FNO+CNN",
          "fno_ffnn_vk": "FNO_FFNN, variable K"}


def known_methods() -> tuple[str, ...]:
    return CLASSICAL + tuple(ESTIMATORS)


def check_methods(names) -> list[str]:
    unknown = [n for n in names if n not in known_methods()]
    if unknown:
        raise PayloadIDError(f"unknown method(s) {', '.join(unknown)}; known: {', '.join(known_methods())}.")
    return list(names)


@dataclass
class Split:
    """Runs of one trajectory on one twin with their true masses, the unloaded run of that
    twin (not among the runs) and a reference run of known mass for the classical calibration."""
    label: str
    robot: str
    runs: list[Recording]
    masses: np.ndarray
    unloaded: Recording
    reference: Recording | None = None
    reference_mass: float | None = None
    meta: dict = field(default_factory=dict)


def split_from(label: str, robot: str, runs, masses, reference_mass: float | None = None,
               keep_unloaded: bool = False) -> Split:
    """A split from a dataset's runs: its first 0 kg run is the unloaded run (and leaves the
    runs unless keep_unloaded), the run nearest reference_mass the reference."""
    masses = np.asarray(masses, float)
    zero = np.where(masses == 0)[0]
    if zero.size == 0:
        raise PayloadIDError(f"{label}: no unloaded (0 kg) run.")
    u = int(zero[0])
    keep = [k for k in range(len(runs)) if keep_unloaded or k != u]
    ref = ref_m = None
    pos = np.where(masses > 0)[0]
    if reference_mass is not None and pos.size:
        r = int(pos[np.argmin(np.abs(masses[pos] - reference_mass))])
        ref, ref_m = runs[r], float(masses[r])
    return Split(label, robot, [runs[k] for k in keep], masses[keep], runs[u], ref, ref_m)


def _classical(name, spec, split: Split, calib_from: Split) -> dict:
    cal = calibrate(spec, calib_from.unloaded, calib_from.reference, calib_from.reference_mass)
    est, std, com, secs, refused = [], [], [], [], 0
    for r in split.runs:
        t0 = time.perf_counter()
        try:
            e = METHODS[name](spec, calibration=cal).fit(r, split.unloaded)
        except PayloadIDError:  # a run no heavier than the unloaded one: the method reports nothing carried
            est.append(0.0)
            std.append(0.0)
            com.append([0.0, 0.0, 0.0])
            refused += 1
            continue
        secs.append(time.perf_counter() - t0)
        est.append(e.mass_)
        std.append(e.mass_std_)
        com.append([float(x) for x in e.com_])
    return {"estimate": est, "std": std, "com": com, "identify_s": float(np.median(secs)) if secs else float("nan"),
            "refused": refused}


def evaluate(name: str, train: Split, tests: list[Split], settings: dict | None = None,
             calibrate_on: str = "train") -> dict:
    """One method: estimates, stds and metrics on each test split, with its times.
    calibrate_on: the classical methods calibrate on the 'train' split's reference or on each
    test split's 'own' (a twin of its own). With 'own' a network reads each test split through
    that split's calibration and calibrates itself on the same reference run (read_known);
    with 'train' it reads the runs as recorded (the training drive)."""
    spec = get_robot(train.robot)
    out = {"method": name, "label": LABELS.get(name, name), "settings": dict(settings or {}), "tests": {}}
    t0 = time.perf_counter()
    if name in CLASSICAL:
        for s in tests:
            r = _classical(name, spec, s, s if calibrate_on == "own" and s.reference is not None else train)
            out["tests"][s.label] = dict(r, truth=s.masses.tolist(),
                                         metrics=load_metrics(r["estimate"], r["std"], s.masses))
        out["identify_s"] = float(np.nanmedian([t["identify_s"] for t in out["tests"].values()]))
        out["train_s"] = 0.0
        return out
    if name not in ESTIMATORS:
        raise PayloadIDError(f"method {name!r} is not built; built: {', '.join(CLASSICAL + tuple(ESTIMATORS))}.")
    # the split's unloaded run is the network's too, as it is the classical methods' (another 0 kg
    # run of the split would read every load with the two runs' difference)
    net = ESTIMATORS[name](**(settings or {})).fit(train.runs + [train.unloaded],
                                                   np.r_[train.masses, 0.0], unloaded=train.unloaded)
    out["train_s"] = time.perf_counter() - t0
    out["history"] = net.history_
    out["epochs_run"] = len(net.history_)
    for s in tests:
        if s.robot != train.robot:
            net.use_robot(s.robot)
        refused = None
        if calibrate_on == "own" and s.reference is not None:  # the split's drive, as the classical methods read it
            try:
                net.use_calibration(calibrate(get_robot(s.robot), s.unloaded, s.reference, s.reference_mass))
                net.read_known(s.reference, s.reference_mass, unloaded=s.unloaded)
            except PayloadIDError as e:  # read as recorded, and said
                net.use_calibration(None)
                refused = str(e)
        pred = net.predict(s.runs, unloaded=s.unloaded)
        net.use_calibration(None)
        est = [p["mass_kg"] for p in pred]
        std = [p["mass_std_kg"] for p in pred]
        out["tests"][s.label] = {"estimate": est, "std": std, "truth": s.masses.tolist(),
                                 "metrics": load_metrics(est, std, s.masses), "calibration_refused": refused}
        if s.robot != train.robot:
            net.use_robot(train.robot)
    one = tests[0].runs[0]
    with torch.no_grad():
        reps = []
        for _ in range(3):
            t1 = time.perf_counter()
            net.predict([one], unloaded=tests[0].unloaded)
            reps.append(time.perf_counter() - t1)
    out["identify_s"] = float(np.median(reps))
    # the deployed model: one window of the same run in its exported graph (NaN: no one graph)
    try:
        out["graph_window_s"] = net.graph_latency(one, unloaded=tests[0].unloaded)
    except PayloadIDError:  # a run the exported graph cannot read (another robot's, say)
        out["graph_window_s"] = float("nan")
    return out


def evaluate_job(args) -> dict:
    """evaluate() as one job of an executor: (name, train, tests, settings, calibrate_on)."""
    return evaluate(*args)
