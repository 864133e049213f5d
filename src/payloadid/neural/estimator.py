"""Neural payload identification behind the shared estimator contract.

fit(recordings, masses) aligns every run to the first one (the reference: the trajectory
the model knows), cuts windows at the same phases, fits normalisers on the training
recordings only, trains with Adam on MSE (seed 2) with early stopping on recordings held
out, and fits an uncertainty head whose scale is then calibrated on those held-out
recordings. predict(recordings) averages the windows of each run (physics_fno: its least
squares over all of them at once, and the mean of their corrections).

A checkpoint (torch.save of plain types) carries the settings, the weights, the
normalisers, the reference positions, the training summary and a schema version, so
load(path) rebuilds everything.
"""

from __future__ import annotations

import functools
import hashlib
import time
from pathlib import Path

import numpy as np
import torch
from scipy.stats import chi2

from payloadid import __version__
from payloadid.errors import PayloadIDError
from payloadid.identification.base import (
    UNCERTAIN_TEXT, NotFittedError, PayloadEstimator, register, uncertain_mass_warning,
)
from payloadid.identification.calibration import DRIVE_FACTOR, drive_prior
from payloadid.identification.choice import jackknife_cov
from payloadid.identification.classical import load_calibration
from payloadid.identification.reference import calibrate
from payloadid.identification.solve import one_blas_thread
from payloadid.neural.config import TrainConfig, model_size
from payloadid.neural.data import (
    Normaliser, Reference, WindowConfig, channel_names, make_reference, signal_set, split_by_recording, windows,
)
from payloadid.neural.models import MODELS, build_model
from payloadid.recording.record import Recording
from payloadid.robots.catalog import get_robot
from payloadid.signal.prepare import SignalConfig, drive_torque, prepare_pair

CHECKPOINT_SCHEMA = 1
VALIDATION_SHARE = 0.2
OUT_OF_RANGE = 4.0  # a window whose channel means are this many training std away is warned about


PHYSICS_MODELS = ("physics_fno", "pinn")  # models on the pair's physics channels (payloadid.neural.physics)


STD_CONFIDENCE = 0.9  # the stated std's scale is this one-sided upper confidence bound
CURRENT_SIGNALS = ("current", "control_current", "current_target")  # what a drive's torque per ampere scales
DRIVE_WARN = 0.02  # an unloaded run's current this far (relative) from the training one's is warned about
DRIVE_SIGNAL = SignalConfig(decimate_to=None)  # the unloaded runs compared sample by sample
# training payloads whose centres of mass all lie within this distance (m) of their mean are at
# one centre of mass: a raw-signal network has then seen no moment but its mass times that one,
# and on the mismatch suite it read payloads 3-7 cm off it 0.09-1.7 kg wrong, up to 7.6 std
# (docs/BENCHMARKS.md, the robust suite's raw networks)
ONE_COM = 0.01
CALIBRATE = "calibrate with a reference mass (payloadid calibrate, then --calibration) for an accurate mass."


def one_torch_thread(predict):
    """Run predict with torch (and BLAS) on one thread. One run's windows are a small batch;
    more threads only wait on each other, and on a machine whose cores are busy (a robot
    cell's PC, a monitor beside other jobs) they wait far longer: no change quiet, 3.4-3.5x
    faster beside two processes of BLAS products (benchmarks/bench_predict_threads.py)."""

    blas_once = one_blas_thread(predict)

    @functools.wraps(predict)
    def wrapped(*args, **kwargs):
        n = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            return blas_once(*args, **kwargs)
        finally:
            torch.set_num_threads(n)

    return wrapped


def training_drive_scales(recordings, masses, robot, braking: bool = False,
                          unloaded: int | None = None) -> tuple[list | None, ...]:
    """The training runs' torque per ampere against the robot's catalog, from their own
    labels: `calibrate` on the unloaded run (index `unloaded`, a 0 kg run; None: the first)
    and the heaviest run (one trajectory), per
    joint, each scale's std, and (braking) each joint's braking ratio; None on a joint whose
    scale that pair does not determine (a wrist the payload hardly loads). All None without
    a robot, a 0 kg run and a loaded one, where the pair determines no joint's scale, or
    where a determined scale is not within a factor of two of the catalog (currents the
    robot's model does not explain). braking: the scales and braking ratios of a fit with
    the drive's braking ratios (the driving torque per ampere), what a calibration that
    fitted them is compared with (use_calibration); without, the ratios are None."""
    masses = np.asarray(masses, float)
    if robot is None or not np.any(masses <= 1e-9) or not np.any(masses > 0):
        return None, None, None
    u = int(np.flatnonzero(masses <= 1e-9)[0]) if unloaded is None else int(unloaded)
    lo = int(np.argmax(masses))
    try:
        # scales as use_calibration compares a calibration's with them: one a joint, or with braking
        # the driving ones of a fit with braking ratios (whose ratios physics_fno's torque reads)
        cal = calibrate(robot, recordings[u], recordings[lo], float(masses[lo]), leave_one_out=False, braking=braking)
    except PayloadIDError:
        return None, None, None
    scales = [float(x) if own else None for x, own in zip(cal.scales, cal.per_joint)]
    stds = [float(x) if own else None for x, own in zip(cal.scale_std, cal.per_joint)]
    ratios = None if cal.braking_ratio is None else [
        float(x) if own else None for x, own in zip(cal.braking_ratio, cal.per_joint)]
    # a drive within DRIVE_FACTOR of its catalog; beyond, the currents do not follow the model
    known = [x for x in scales if x is not None]
    if known and all(1 / DRIVE_FACTOR < x < DRIVE_FACTOR for x in known):
        return scales, stds, ratios
    return None, None, None


UNLOADED_SIGNALS = ("q", "qd", "current")  # what a training unloaded run is kept with


def unloaded_signals(rec: Recording) -> dict:
    """A training unloaded run as plain arrays, to keep with the model."""
    return {"t": rec.t.copy(), **{s: rec.signals[s].copy() for s in UNLOADED_SIGNALS}}


def unloaded_recording_of(d: dict, robot) -> Recording:
    """The recording unloaded_signals kept."""
    return Recording(np.asarray(d["t"]), {s: np.asarray(d[s]) for s in UNLOADED_SIGNALS},
                     {"source": "the training set's unloaded run", "robot": robot})


def unloaded_key(rec: Recording | None) -> str | None:
    """A fingerprint of an unloaded run (its clock and signals), to tell whether two readings
    were taken against the same one (None: none given)."""
    if rec is None:
        return None
    h = hashlib.sha1(np.ascontiguousarray(rec.t, float).tobytes())
    for name in sorted(rec.signals):
        h.update(name.encode())
        h.update(np.ascontiguousarray(rec.signals[name], float).tobytes())
    return h.hexdigest()


def with_current_scale(rec: Recording, scale: np.ndarray, braking: np.ndarray | None = None) -> Recording:
    """The recording with its currents multiplied by scale (per joint), and by braking (per
    joint) too where the current brakes its joint (signal.prepare.drive_torque, the scale in
    place of the torque per ampere; None: nowhere)."""
    qd = rec.signals.get("qd")
    braking = None if qd is None else braking
    sig = {k: (drive_torque(v, qd, scale, braking) if k in CURRENT_SIGNALS else v) for k, v in rec.signals.items()}
    return Recording(rec.t, sig, dict(rec.meta), list(rec.problems))


def joint_spread(readings) -> float:
    """The std of a reading from its readings with each joint left out in turn (kg): the
    jackknife over joints (identification.choice.jackknife_cov, as TS's over time blocks)."""
    return float(np.sqrt(jackknife_cov(np.asarray(readings, float)[:, None])[0, 0]))


def in_quadrature(parts: dict) -> float:
    """A std from its independent parts (mass_std_parts_kg)."""
    return float(np.sqrt(sum(v * v for v in parts.values())))


def std_scale(z: np.ndarray, groups=None) -> float:
    """Scale of the stated std from the held-out recordings' errors in std units z: the
    upper STD_CONFIDENCE bound on their RMS (chi-square), not the RMS itself. The RMS of four
    held-out recordings (the seed-2 protocol's default size) falls short of the true one with
    probability 0.59, by 30 % or more with probability 0.26; the bound is 1.94x that RMS for
    four. groups (the held-out loads): runs of one load share most of their error (a network's
    error follows the load), so each load counts as one degree of freedom, its runs' mean
    square as its value."""
    z = np.asarray(z, float).ravel()
    if groups is None:
        sq, dof = np.sum(z**2), z.size
    else:
        g = np.asarray(groups).ravel()
        keys = np.unique(g)
        sq, dof = sum(float(np.mean(z[g == k] ** 2)) for k in keys), keys.size
    # a floor against zero only: a network kept at its untrained start (physics_fno's least squares)
    # has a variance head that says nothing, whose std can be 1e4 x its errors (a floor of 1e-3
    # stated 89 g for errors of 2 g on the UR10e twin); the scale is what brings it to them
    return float(max(np.sqrt(sq / chi2.ppf(1 - STD_CONFIDENCE, dof)), 1e-12))


def with_uncertain_warning(row: dict) -> dict:
    """The predict row with the uncertain-mass warning for its final std (one only: a row
    passed on by a member network, as variable K's, is said again for its own std)."""
    row["warnings"] = [w for w in row["warnings"] if not w.startswith(UNCERTAIN_TEXT)] + uncertain_mass_warning(
        row["mass_kg"], row["mass_std_kg"])
    return row


def example_scale(z: np.ndarray, loads: np.ndarray) -> float:
    """The RMS of the example runs' errors in std units z, each load counting once (its runs'
    mean square): a floor under the held-out calibration (std_scale), since a network's errors
    on runs it saw are no larger, in expectation, than on runs it did not."""
    z, loads = np.asarray(z, float).ravel(), np.asarray(loads).ravel()
    return float(np.sqrt(np.mean([np.mean(z[loads == k] ** 2) for k in np.unique(loads)])))


def unloaded_index(recordings: list[Recording], masses: np.ndarray, unloaded: Recording | None) -> int | None:
    """The index of the training set's unloaded run: unloaded (one of recordings, at 0 kg), or
    by default the first 0 kg run (None: there is none). A model that reads the torque
    difference against it reads every run against another unloaded run with a bias of its
    own, the two runs' difference (the seed-2 suite, docs/BENCHMARKS.md: 2.4 g RMSE, 0.9 g against
    the training run)."""
    zero = np.asarray(masses, float) <= 1e-9
    if unloaded is None:
        return int(np.argmax(zero)) if zero.any() else None
    k = next((k for k, r in enumerate(recordings) if r is unloaded), None)
    if k is None:
        raise PayloadIDError("the unloaded run given to train on is not one of the training recordings.")
    if not zero[k]:
        raise PayloadIDError(f"the unloaded run given to train on is labelled {masses[k]:g} kg, not 0 kg.")
    return k


def line_loo_errors(pred: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(runs,) each run's error (in truth's units) when its mass is read through the line
    pred = c + d truth fitted on the other runs: how well a reading predicts a run it was not
    fitted on (the PRESS residuals of the line, r / (1 - h))."""
    pred, truth = np.asarray(pred, float), np.asarray(truth, float)
    d, c = np.polyfit(truth, pred, 1)
    a = np.column_stack([np.ones_like(truth), truth])
    h = np.einsum("ij,jk,ik->i", a, np.linalg.pinv(a.T @ a), a)  # (runs,) the line's leverages
    return (pred - c - d * truth) / (1.0 - np.minimum(h, 0.999)) / d


def output_fit(pred: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """(a, b): the trained network's mass read as a + b x its output. Its run means on its
    example runs against their masses, as a calibration line pred = c + d truth inverted
    (a = -c / d, b = 1 / d): a network that ends training with its scale a little off (Adam
    moves a scale of 1 by about its step size, 1e-3, every step, and early stopping keeps one
    such epoch: 0.25 % is 10 g at 4 kg) reads its own training loads off by that scale, and
    the line takes it out. Identity with fewer than 3 loads (two points would fit exactly),
    a slope off by more than 2x (a network that has not learned the mass), or a line the
    run means do not tell from the identity (line_is_supported): with few runs that each
    carry an error of their own, the line fits those errors, as on the seed-1 suite's
    polishing runs (a contact force of its own phase in each; docs/BENCHMARKS.md)."""
    pred, truth = np.asarray(pred, float), np.asarray(truth, float)
    if np.unique(np.round(truth, 9)).size < 3:
        return 0.0, 1.0
    d, c = np.polyfit(truth, pred, 1)
    if not 0.5 <= d <= 2.0 or not line_is_supported(pred, truth, c, d):
        return 0.0, 1.0
    return float(-c / d), float(1.0 / d)


LINE_LEVEL = 0.95  # the line is taken where the identity is outside its joint confidence region at this level


def line_is_supported(pred: np.ndarray, truth: np.ndarray, c: float, d: float) -> bool:
    """Whether the fitted line pred = c + d truth differs from pred = truth beyond its
    scatter: the Wald statistic of (c, d - 1) against their least-squares covariance (the
    residual variance of the run means) above chi-square with 2 degrees of freedom at
    LINE_LEVEL (the rule clearly_better applies to an epoch, for a line)."""
    x = np.column_stack([np.ones_like(truth), truth])
    r = pred - x @ np.array([c, d])
    dof = pred.size - 2
    s2 = float(r @ r) / dof if dof > 0 else 0.0
    delta = np.array([c, d - 1.0])
    if s2 <= 0.0:  # the means lie on the line: any departure from the identity is real
        return bool(np.any(delta != 0))
    wald = float(delta @ (x.T @ x) @ delta) / s2
    return wald > chi2.ppf(LINE_LEVEL, 2)


def clearly_better(errs: np.ndarray, start: np.ndarray) -> bool:
    """Whether a trained epoch's held-out losses (one a run) beat the start's by more than
    twice the standard error of their paired difference. The start that is an estimate
    (physics_fno's least squares) is replaced only so: on the demo's four held-out runs an
    epoch that beat the start on their mean read the unseen loads at 13.5 g against 5.3 g, its
    std covering 47 % (docs/NEURAL.md); the lowest of many noisy scores is low by chance."""
    d = np.asarray(errs, float) - np.asarray(start, float)
    if d.size < 2:
        return bool(d.mean() < 0)
    return bool(d.mean() + 2.0 * d.std(ddof=1) / np.sqrt(d.size) < 0)


def prepared(net, x: torch.Tensor, chunk: int) -> tuple[torch.Tensor, ...]:
    """A network's inputs for every row of x: its prepare(x) (what forward computes without
    weights, once instead of every epoch) where it has one, else (x,)."""
    if not hasattr(net, "prepare"):
        return (x,)
    with torch.no_grad():
        parts = [net.prepare(x[b:b + chunk]) for b in range(0, x.shape[0], chunk)]
    return tuple(torch.cat(p) for p in zip(*parts))


def run(net, inputs: tuple[torch.Tensor, ...]) -> torch.Tensor:
    """The network on inputs from prepared(): forward(x) itself, or forward_prepared."""
    return net.forward_prepared(*inputs) if hasattr(net, "prepare") else net(*inputs)


def training_coms(recordings, masses, coms=None) -> tuple[list | None, float | None]:
    """The mean centre of mass (m, flange frame) of the loaded training runs' payloads and the
    largest distance of one from it; (None, None) where a loaded run's is not known. coms:
    per run, its centre of mass or None (default: the recording's meta, as a twin writes it)."""
    pts = []
    for k, (r, m) in enumerate(zip(recordings, masses)):
        if not m > 0:
            continue
        c = coms[k] if coms is not None else (r.meta.get("payload") or {}).get("com")
        if c is None or len(c) < 3 or not np.all(np.isfinite(np.asarray(c, float)[:3])):
            return None, None
        pts.append(np.asarray(c, float)[:3])
    if not pts:
        return None, None
    p = np.array(pts)
    mean = p.mean(axis=0)
    return [float(x) for x in mean], float(np.linalg.norm(p - mean, axis=1).max())


def payload_com_warning(summary: dict, model: str) -> list[str]:
    """What a network that reads raw signals cannot tell: a payload's moment (mass times centre of
    mass) from its mass, where its training payloads had one centre of mass or none was given.
    physics_fno and the PINN read the payload regressor, whose columns hold the moment apart."""
    if model in PHYSICS_MODELS:
        return []
    c, spread = summary.get("payload_com_m"), summary.get("payload_com_spread_m")
    tail = ("a network that reads raw signals takes part of a payload's moment for mass, so a payload whose "
            "centre of mass lies elsewhere reads wrong by more than its std says (physics_fno reads the moment "
            "apart).")
    if c is None:
        return ["the training payloads' centres of mass are not known (labels.csv: com_x_m, com_y_m, com_z_m): "
                + tail]
    if spread > ONE_COM:
        return []
    at = ", ".join(f"{x * 1e3:.0f}" for x in c)
    return [f"every training payload had its centre of mass at ({at}) mm, within {spread * 1e3:.0f} mm: " + tail]


class NeuralEstimator(PayloadEstimator):
    """model: a name in payloadid.neural.models.MODELS (None: the class's own)."""

    family = "neural"
    fitted_attr = "net_"
    default_model = "fno_ffnn"  # this class cuts raw-signal windows; physics_fno has its own (neural.physics)
    normalise_inputs = True
    _d = TrainConfig  # the defaults live in one place (the CLI reads them too)

    def __init__(self, model: str | None = None, robot: str | None = None, signals=_d.signals,
                 width: int | None = _d.width, modes: int | None = _d.modes, layers: int | None = _d.layers,
                 window: int = _d.window, hop: int = _d.hop,
                 predict_hop: int = _d.predict_hop, rate: float | None = _d.rate, epochs: int = _d.epochs,
                 lr: float = _d.lr, batch: int = _d.batch, patience: int = _d.patience, seed: int = _d.seed,
                 threads: int | None = None, validation: str = _d.validation):
        self.model, self.robot, self.signals = model, robot, signals
        self.validation = validation
        self.width, self.modes, self.layers = width, modes, layers
        self.window, self.hop, self.predict_hop, self.rate = window, hop, predict_hop, rate
        self.epochs, self.lr, self.batch, self.patience, self.seed, self.threads = epochs, lr, batch, patience, seed, threads

    # ---- settings -----------------------------------------------------------------------
    @property
    def model_name(self) -> str:
        return self.model or self.default_model

    def _model_settings(self) -> dict:
        name = self.model_name
        if name not in MODELS:
            raise PayloadIDError(f"unknown model {name!r}; known: {', '.join(sorted(MODELS))}.")
        import inspect

        accepted = inspect.signature(MODELS[name].__init__).parameters
        return {k: v for k, v in self.size().items() if k in accepted}

    def size(self) -> dict:
        """The network's width, modes and layers: those set, else its model's own (model_size)."""
        return model_size(self.model_name, self.width, self.modes, self.layers)

    def _check(self):
        if self.model_name in PHYSICS_MODELS and type(self).default_model != self.model_name:
            raise PayloadIDError(f"{self.model_name} takes physics channels: use "
                                 f"payloadid.neural.ESTIMATORS[{self.model_name!r}].")
        TrainConfig(**{k: getattr(self, k) for k in TrainConfig.__dataclass_fields__ if k != "model"},
                    model=self.model_name)

    # ---- training -----------------------------------------------------------------------
    def fit(self, recordings: list[Recording], masses, progress=None, held_loads: int = 1,
            coms=None, unloaded: Recording | None = None) -> "NeuralEstimator":
        """recordings: runs of one trajectory with known payload masses (kg). held_loads: loads the
        validation split holds out at least, where there are enough (variable K sets its ranges
        on them). coms: each run's payload centre of mass (m, flange frame) or None (default:
        the recordings' own, a twin's); only said, never trained on (payload_com_warning).
        unloaded: which of the recordings (a 0 kg one) is the training set's unloaded run, the
        one a model that reads the torque difference compares with and predict reads against
        by default (default: the first 0 kg run)."""
        self._check()
        t0 = time.perf_counter()
        masses = all_masses = np.asarray(masses, float)
        if len(recordings) != masses.shape[0] or len(recordings) < 2:
            raise PayloadIDError("training needs at least two recordings, each with its mass.")
        k0 = unloaded_index(recordings, masses, unloaded)
        if np.unique(np.round(masses, 9)).size < 2:  # a network would learn a constant
            raise PayloadIDError(f"training needs runs of at least two different masses; all {len(masses)} are "
                                 f"{masses[0]:g} kg, from which no network learns how the signals change with the mass.")
        robots = {r.meta.get("robot") for r in recordings} - {None}
        robot = self.robot or (robots.pop() if len(robots) == 1 else None)
        torch.manual_seed(self.seed)
        np.random.seed(self.seed)
        if self.threads:
            torch.set_num_threads(int(self.threads))
        win = WindowConfig(length=self.window, hop=self.hop, predict_hop=self.predict_hop, rate=self.rate)
        # the drive of the training runs, from their own labels: before the windows, which a model
        # that reads the torque (physics_fno) takes its braking ratios from
        drive = training_drive_scales(recordings, all_masses, robot, unloaded=k0)
        drive_braking = training_drive_scales(recordings, all_masses, robot, braking=True, unloaded=k0)
        sig, ref, xs, masses = self._training_windows(recordings, masses, win, robot, k0, drive_braking[2])
        tr, va = self._split(masses, held_loads)
        x_tr = np.concatenate([xs[k] for k in tr])
        y_tr = np.concatenate([np.full(xs[k].shape[0], masses[k]) for k in tr])
        xnorm = self.x_stats_ = Normaliser.fit(x_tr, axis=(0, 2))  # what predict's out-of-range warning compares with
        if not self.normalise_inputs:
            xnorm = Normaliser(np.zeros_like(xnorm.mean), np.ones_like(xnorm.std))
        ynorm = Normaliser(np.float32(masses[tr].mean()), np.float32(max(masses[tr].std(), 1e-3)))
        extra = self._model_extra(ynorm)
        net = build_model(self.model_name, channels=x_tr.shape[1], length=win.length, **self._model_settings(),
                          **extra)
        self._start_model(net, x_tr, [xs[k] for k in tr], masses[tr])
        norm_x = lambda x: (x - xnorm.mean[None, :, None]) / xnorm.std[None, :, None]  # noqa: E731
        xt = torch.from_numpy(norm_x(x_tr).astype(np.float32))
        yt = torch.from_numpy(((y_tr - ynorm.mean) / ynorm.std).astype(np.float32))
        xv = [torch.from_numpy(norm_x(xs[k]).astype(np.float32)) for k in va]
        pt, pv = prepared(net, xt, self.batch), [prepared(net, x, self.batch) for x in xv]
        moved = [self._run_moved(net, x) for x in xv]  # weightless, like prepare: once, not every epoch
        opt = torch.optim.Adam(net.parameters(), lr=self.lr)
        gen = torch.Generator().manual_seed(self.seed)
        history, best, best_state, stale, best_epoch, start = [], np.inf, None, 0, 0, None
        if len(va) and getattr(net, "start_is_an_estimate", False):  # physics_fno: its least squares
            start = self._val_errors(net, pv, [masses[k] for k in va], ynorm, moved)
            best = float(start.mean())
            best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
        for epoch in range(int(self.epochs)):
            net.train()
            perm = torch.randperm(xt.shape[0], generator=gen)
            total = 0.0
            for b in range(0, xt.shape[0], self.batch):
                idx = perm[b:b + self.batch]
                out = run(net, tuple(p[idx] for p in pt))  # (batch, 2)
                mean, logvar = out[:, 0], out[:, 1].clamp(-12, 8)
                mse = torch.mean((mean - yt[idx]) ** 2)
                # the variance head learns the size of the (detached) error: the mean's training stays MSE
                nll = torch.mean(logvar + (mean.detach() - yt[idx]) ** 2 / torch.exp(logvar))
                loss = mse + 0.1 * nll + self._extra_loss(net, xt[idx])
                opt.zero_grad()
                loss.backward()
                opt.step()
                total += float(mse.detach()) * idx.shape[0]
            train_mse = total / xt.shape[0]
            errs = self._val_errors(net, pv, [masses[k] for k in va], ynorm, moved) if len(va) else None
            val = float(errs.mean()) if len(va) else train_mse
            history.append({"epoch": epoch + 1, "train_mse": train_mse, "val_mse": val})
            if progress:
                progress(epoch + 1, train_mse, val)
            if val < best - 1e-9 and (start is None or best_epoch > 0 or clearly_better(errs, start)):
                best, stale, best_epoch = val, 0, epoch + 1
                best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
            else:
                stale += 1
                if stale >= self.patience:
                    break
        if best_state is not None:
            net.load_state_dict(best_state)
        net.eval()
        self.net_, self.signals_, self.reference_, self.window_ = net, tuple(sig), ref, win
        self.x_norm_, self.y_norm_, self.robot_, self.model_extra_ = xnorm, ynorm, robot, extra
        self.dof_ = recordings[0].dof
        self.channels_ = int(x_tr.shape[1])
        self.history_ = history
        self.output_fit_ = (0.0, 1.0)  # a refit reads its new outputs as they are, not through the old line
        # the windows predict reads, every predict_hop samples (the training windows at the same
        # start; all of them where the hops do not divide): all runs share the trajectory, so a
        # subset of windows has a bias of its own
        seen = [x[::self.predict_hop // self.hop] if self.predict_hop % self.hop == 0 else x for x in xs]
        # the output's line on every example run, the held-out loads too
        first = np.array([self._predict_windows(x) for x in seen])  # (runs, 2): mass and std as output
        self.output_fit_ = output_fit(first[:, 0], masses)
        # every example run through the line (affine: a + b x the mass, |b| x the std), in its std's units
        a, b = self.output_fit_
        z = (a + b * first[:, 0] - masses) / (abs(b) * first[:, 1])
        self.std_scale_ = 1.0
        groups = np.round(masses, 9)
        if start is not None and best_epoch == 0 and np.unique(groups).size >= 3:
            # kept at its untrained start (physics_fno's least squares), the network is a fixed
            # reading of each run through a line fitted on the runs: every example run read
            # through the line fitted on the others is out of sample (line_loo_errors), each
            # load counted once. The held-out loads alone are two on the seed-2 protocol, whose
            # upper confidence bound is 3.1x their RMS: on the mismatch suite's ur5-default the
            # stated std was 3.2 g a run for errors of 0.8 g RMS (docs/NEURAL.md)
            loo = line_loo_errors(first[:, 0], masses) / (abs(b) * first[:, 1])
            self.std_scale_ = std_scale(loo, groups)
            self.std_calibration_ = "every example run through the line of the others"
        elif len(va):  # calibrate the stated std on the held-out recordings
            loads = self._split_kind(masses) == "loads"
            self.std_scale_ = std_scale(z[va], groups[va] if loads else None)
            self.std_calibration_ = "the held-out recordings"
        else:
            self.std_calibration_ = "none"
        # and never below what the example runs themselves show (held-out and trained on alike): a
        # network that has not learned the mass reads about the training mean, which a held-out
        # load in the middle of the range fits (the seed-1 dynamic scenarios' FNO: 25 % coverage without it)
        self.std_scale_ = max(self.std_scale_, example_scale(z, groups))
        self.summary_ = {
            "robot": robot, "model": self.model_name, "signals": list(sig), "channels": self.channels_,
            "rate_hz": ref.rate, "window": win.to_dict(), "load_range_kg": [float(masses.min()), float(masses.max())],
            "masses_kg": sorted({float(m) for m in masses}), "recordings": len(xs),
            "train_recordings": int(len(tr)), "validation_recordings": int(len(va)), "validation": self._split_kind(masses),
            "validation_masses_kg": sorted({float(masses[k]) for k in va}),
            "windows_per_recording": int(xs[0].shape[0]), "trajectory": ref.fingerprint(),
            "epochs_run": len(history), "best_epoch": best_epoch, "best_val_mse": float(best), "std_scale": self.std_scale_,
            "std_calibrated_on": self.std_calibration_,
            "output_fit": list(self.output_fit_),
            "train_time_s": time.perf_counter() - t0, "parameters": int(sum(p.numel() for p in net.parameters())),
        }
        self.summary_["drive_scales"], self.summary_["drive_scale_std"], _ = drive
        (self.summary_["drive_scales_braking"], self.summary_["drive_scale_std_braking"],
         self.summary_["drive_braking_ratios"]) = drive_braking
        self.summary_.update(self._summary_extra())
        self.summary_["payload_com_m"], self.summary_["payload_com_spread_m"] = training_coms(
            recordings, all_masses, coms)
        self.drive_reference_ = self._drive_reference(recordings, k0)
        self.current_scale_ = self.current_braking_scale_ = None
        self.train_time_s_ = self.summary_["train_time_s"]
        return self

    def _summary_extra(self) -> dict:
        """What a model family adds to the training summary (the choices its training made)."""
        return {}

    def _start_model(self, net, x_tr: np.ndarray, runs: list[np.ndarray], masses: np.ndarray) -> None:
        """Set what a new network takes from its training windows besides its weights; saved
        with its state. x_tr: (windows, channels, time), every training run's windows, the
        runs (each (windows, channels, time)) one after the other; masses: the runs', kg."""

    def _split(self, masses, held_loads: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """Training and held-out indices of the examples with these masses."""
        return split_by_recording(len(masses), VALIDATION_SHARE, self.seed,
                                  masses if self.validation == "loads" else None, int(held_loads))

    def _split_kind(self, masses) -> str:
        """What _split holds out for these masses: loads, or recordings at random."""
        return "loads" if self.validation == "loads" and np.unique(np.round(masses, 9)).size >= 3 else "recordings"

    def _training_windows(self, recordings, masses, win, robot, unloaded: int | None, braking=None):
        """(signals, reference, windows of each run, their masses): runs aligned to the first.
        unloaded: the index of the training set's unloaded run (unloaded_index), and braking the
        training runs' braking ratios (training_drive_scales), which only a model that reads
        the torque difference against it uses."""
        sig = signal_set(recordings, self.signals)
        ref = make_reference(recordings[0], win)
        return sig, ref, [windows(ref, r, sig, win.length) for r in recordings], masses

    needs_unloaded = False  # physics_fno: True

    @property
    def input_signals(self) -> tuple[str, ...]:
        """The signals predict reads from a recording."""
        return self.signals_

    def _run_windows(self, rec: Recording, unloaded=None) -> np.ndarray:
        return windows(self.reference_, rec, self.signals_, self.window_.length, self.reference_.predict_offsets)

    def graph_input(self, rec: Recording, unloaded: Recording | None = None) -> np.ndarray:
        """The exported graph's input x for one run (windows, channels, time), float32, in the
        recordings' units: its windows every predict_hop samples, as predict cuts them (against
        `unloaded`, default the training set's, for a model that reads the torque difference;
        no calibration). Given them as one batch, the graph's run_mass and run_mass_std
        (export_onnx with run_outputs) are predict's mass and std of the run."""
        self._check_fitted()
        return np.ascontiguousarray(self._run_windows(rec, unloaded), dtype=np.float32)

    def _run_windows_and_currents(self, rec: Recording, unloaded=None) -> tuple[np.ndarray, np.ndarray]:
        """The run's windows and what of them a drive's torque per ampere multiplies (the
        current channels' measured part, _scaled_windows): here the windows themselves."""
        x = self._run_windows(rec, unloaded)
        return x, x

    def _channel_names(self) -> list[str]:
        return channel_names(self.signals_, self.dof_)

    def _check_robot(self, r: Recording) -> None:
        if r.meta.get("robot") and self.robot_ and r.meta["robot"] != self.robot_:
            raise PayloadIDError(f"{r.meta.get('source', 'the recording')} was recorded on {r.meta['robot']!r}; the "
                                 f"model was trained on {self.robot_!r}.")

    def _extra_state(self) -> dict:
        return {}

    def _model_extra(self, ynorm) -> dict:
        """Settings of a new network besides width, modes and layers (kept as model_extra_)."""
        return {}

    def _extra_loss(self, net, x):
        """A term added to the training loss (the PINN's physics residual); none by default."""
        return 0.0

    def _load_extra(self, ck: dict) -> None:
        pass

    def _val_errors(self, net, pv, ys, ynorm, moved) -> np.ndarray:
        """(held-out runs,) each run's held-out loss (normalised mass). pv: each held-out run's
        inputs as prepared(); moved: the same runs' _run_moved. A network whose start is an estimate
        (physics_fno: its least squares) is scored by each run's mass as predict reads a run
        (the mean of its windows, plus _run_shift): on the windows one by one, a
        correction that steadied each window while it moved the run's mean scored better than
        the start and read the runs worse. A network from random weights is scored on its
        windows one by one: the runs' score, six numbers,
        stopped fno_ffnn and ffnn early and they read about twice as badly (docs/BENCHMARKS.md,
        "held-out runs scored as predict reads them")."""
        whole = getattr(net, "start_is_an_estimate", False)
        net.eval()
        with torch.no_grad():
            errs = []
            for p, m, y in zip(pv, moved, ys):
                e = run(net, p)[:, 0] - (y - ynorm.mean) / ynorm.std  # (windows,)
                errs.append(float((e.mean() + self._run_shift(net, m)) ** 2 if whole else torch.mean(e ** 2)))
        return np.asarray(errs)

    def _reads_run_least_squares(self, net) -> bool:
        """Whether a run's reading adds its _run_shift to the mean of its windows (physics_fno's
        least squares over the whole run): not here."""
        return False

    def _run_moved(self, net, x: torch.Tensor) -> float:
        """The part of a run's reading that its windows one by one do not give, from its windows
        x (windows, channels, time) as the network reads them, before any weight: nothing here;
        physics_fno reads its least squares over the whole run."""
        return 0.0

    def _joint_readings(self, x: np.ndarray) -> np.ndarray | None:
        """A run's reading with each joint left out in turn, from its windows x, where the model
        reads so (physics_fno on another robot); their spread (joint_spread) is then a part of
        the std. None here."""
        return None

    def _run_shift(self, net, moved: float) -> float:
        """What a run's mass adds to the mean of its windows' outputs (normalised mass units),
        from its _run_moved and the network's weights: nothing here."""
        return 0.0

    def _predict_windows(self, x: np.ndarray) -> tuple[float, float]:
        """Mass and its (uncalibrated) std from one run's windows (n, channels, time)."""
        return self._predict_many([x])[0]

    def _predict_many(self, xs: list[np.ndarray]) -> list[tuple[float, float]]:
        """_predict_windows of several runs' windows in one pass of the network."""
        if not xs:
            return []
        xt = self._network_input(np.concatenate(xs))  # (sum of n, channels, time)
        with torch.no_grad():
            out = self.net_(xt).numpy()
        res = []
        a, b = self.output_fit_
        sizes = [len(v) for v in xs]
        for part, xr in zip(np.split(out, np.cumsum(sizes)[:-1]), torch.split(xt, sizes)):
            shift = self._run_shift(self.net_, self._run_moved(self.net_, xr))
            mean = a + b * ((part[:, 0] + shift) * self.y_norm_.std + self.y_norm_.mean)
            var = np.exp(np.clip(part[:, 1], -12, 8)) * (b * self.y_norm_.std) ** 2
            # windows of one run share its noise and drift: their spread is not divided down
            res.append((float(mean.mean()), float(np.sqrt(np.mean(var) + np.var(mean)))))
        return res

    def _network_input(self, x: np.ndarray) -> torch.Tensor:  # (n, channels, time) -> the same, float32
        """Windows x as the network reads them: normalised by the training set's normaliser, or
        as they are where the network takes its channels in their units (normalise_inputs
        False: its normaliser is (0, 1), and a pass over every sample in float64 cost a third
        of a prediction with the drive check's ten sets of windows)."""
        if not self.normalise_inputs:
            return torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))
        return torch.from_numpy(((x - self.x_norm_.mean[None, :, None]) / self.x_norm_.std[None, :, None])
                                .astype(np.float32))

    # ---- prediction ---------------------------------------------------------------------
    def use_calibration(self, calibration) -> "NeuralEstimator":
        """Read another drive's currents on the training data's scale: a calibration of the
        robot the recordings come from (payloadid calibrate, a reference mass on it) against
        the training runs' own (summary_["drive_scales"], found when training; for a
        calibration with braking ratios, "drive_scales_braking", the training runs' driving
        torque per ampere from a fit with them). Every
        current predict is given (the runs, and an unloaded run passed to it) is multiplied
        by the ratio of their torque-per-ampere scales, joint by joint; the training set's
        own unloaded run is not. A joint whose scale either calibration leaves undetermined
        keeps its currents (ratio 1). On another robot (use_robot) every joint takes the
        calibration's estimate, over the training drive's common scale: on the mismatch
        suite's KR 20s the 15 kg payloads read -36 / +61 g with the training arm's joints'
        scales and open joints kept, -18 / +24 g so (TS -9 / +26 g; docs/BENCHMARKS.md).
        None: currents as recorded. Clears read_known's gain."""
        self._check_fitted()
        cal = load_calibration(calibration)
        self.known_ = None  # a known run read through another calibration says nothing of this one
        if cal is None:
            self.current_scale_ = self.current_scale_std_ = self.current_scale_terms_ = None
            self.current_scale_own_ = self.current_scale_open_ = self.current_braking_scale_ = None
            return self
        robot = getattr(self, "_feature_robot", None) or self.robot_
        if robot:
            cal.check_robot(robot)
        # like with like: a calibration that fitted braking ratios has the driving torque per ampere
        # for its scales (1.05-1.10 below the braking one on the twins), which one scale a joint
        # averages with the braking; compared with that average, the mismatched twin's masses read
        # 47 g off instead of 17 g (docs/BENCHMARKS.md). A checkpoint from before: the one-scale ones
        kind = "_braking" if cal.braking_ratio is not None and self.summary_.get("drive_scales_braking") else ""
        train = self.summary_.get("drive_scales" + kind)
        if train is None:
            raise PayloadIDError("this model has no drive scales of its training runs (it was trained without a "
                                 "named robot, a 0 kg run and a loaded one, or before they were kept); retrain it "
                                 "to use a calibration.")
        if len(cal.scales) != len(train):
            raise PayloadIDError(f"the calibration has {len(cal.scales)} joints; the model was trained on "
                                 f"{len(train)}.")
        # a checkpoint from before the training scales' std was kept: their error is taken as zero
        t_std = self.summary_.get("drive_scale_std" + kind) or [0.0] * len(train)
        other = bool(robot) and robot != self.robot_
        if other:
            # another robot (use_robot): its joints are not the training drive's, so each joint's
            # ratio is to the training drive's common scale (what the network's line carries), not
            # to that joint's own training scale, whose pattern is the training arm's; and a joint
            # the calibration leaves open takes its estimate too (held by the ratio prior, its error
            # in the std), as TS reads it: its currents kept would be read at the catalog's torque
            # per ampere and the training arm's braking ratio, neither this arm's
            known = [x for x in train if x is not None]
            common = float(np.exp(np.mean(np.log(known)))) if known else 1.0
            train, t_std = [common] * len(train), [0.0] * len(train)
            own = np.ones(len(train), bool)
        else:
            own = np.asarray(cal.per_joint, bool) & np.array([x is not None for x in train])
        t = np.array([x if k else 1.0 for x, k in zip(train, own)], float)  # 1 where the ratio is not formed
        t_std = np.array([x if k and x is not None else 0.0 for x, k in zip(t_std, own)], float)
        c, c_std = np.asarray(cal.scales, float), np.asarray(cal.scale_std, float)
        self.current_scale_ = np.where(own, c / t, 1.0)
        # and where the current brakes, the ratio of the two braking ratios (a drive whose braking
        # torque per ampere alone is 1.1-1.2x the training runs' read 185-256 g off at 0-2 kg by the
        # driving ratio alone; a test). A joint whose training ratio is not known, and a checkpoint
        # from before: its braking currents by the driving ratio
        ratios = self.summary_.get("drive_braking_ratios") if kind else None
        if ratios is not None and other:  # the torque difference reads 1 where it is not known
            ratios = [r if r else 1.0 for r in ratios]
        self.current_braking_scale_ = None if ratios is None else np.array(
            [cr / r if k and r else 1.0 for cr, r, k in zip(cal.braking_ratio, ratios, own)], float)
        self.current_scale_own_ = own  # the joints whose torque per ampere this calibration measured
        # a joint it left open keeps its currents: how far they may then be from the training drive's
        # scale, from the calibration's estimate of that joint where it knows it better than the
        # catalog (NaN elsewhere: the drive part takes the unloaded-current ratio or the catalog)
        known_t = np.array([x is not None for x in train])
        t_all = np.array([x if x is not None else 1.0 for x in train], float)
        usable = ~own & known_t & (c_std / c < drive_prior(get_robot(robot)) if robot else False)
        self.current_scale_open_ = np.where(usable, np.hypot(c / t_all - 1.0, c_std / c), np.nan)
        # the ratio of two estimates: its relative variance is the sum of theirs (what the drive part adds)
        self.current_scale_std_ = np.where(own, np.hypot(c_std / c, t_std / t), 0.0)
        # the same errors as independent terms (relative change of each joint's ratio, variance):
        # the calibration's own (its scale covariance, as TS carries it: joints one reference fixes
        # together err together), then each training scale's
        n = len(train)
        self.current_scale_terms_ = [(np.where(own, f, 0.0), v) for f, v in cal.scale_terms()] + [
            (np.eye(n)[j], float((t_std[j] / t[j]) ** 2)) for j in range(n) if own[j] and t_std[j] > 0]
        return self

    def read_known(self, loaded: Recording | None, mass: float | None = None,
                   unloaded: Recording | None = None) -> "NeuralEstimator":
        """A calibration of the network itself on a run of known mass (mass, kg) from the robot
        the recordings come from: read as predict reads them (through the calibration in use,
        against `unloaded` as predict is given it), and every later mass is multiplied by mass
        / that reading, as TS's calibration makes TS read its reference run as its mass. What
        the network reads otherwise than TS through one calibration (another drive's
        currents; the unloaded run's noise, shared by a calibration made on it and every
        reading) then cancels at the known mass. The std is multiplied too, and carries the
        known reading's own network std in proportion (known_run in mass_std_parts_kg); read
        against the same unloaded run, the drive error the two readings share is taken out of
        it (_with_known). Call it after use_calibration, which clears it. None: no gain."""
        self._check_fitted()
        self.known_ = None
        if loaded is None:
            return self
        src = loaded.meta.get("source", "the known run")
        if mass is None or not np.isfinite(mass) or not mass > 0:
            raise PayloadIDError(f"the known mass of {src} must be a positive number of kg, got {mass!r}.")
        row = self.predict([loaded], unloaded=unloaded)[0]
        reading = float(row["mass_kg"])
        drive = row.get("drive")
        if not 0.5 * mass < reading < 2.0 * mass:
            raise PayloadIDError(f"the network reads {src} as {reading:.3g} kg, not near its known {mass:g} kg: "
                                 "another robot or trajectory than the recordings', or a drive a calibration "
                                 "must first bring back (use_calibration); no gain taken.")
        own = row.get("mass_std_parts_kg", {}).get("network", row["mass_std_kg"])
        self.known_ = {"file": src, "mass_kg": float(mass), "reading_kg": reading, "gain": float(mass) / reading,
                       "relative_std": float(own) / reading, "unloaded": unloaded_key(unloaded),
                       "drive_slope": None if drive is None else drive["slope_kg"],
                       "joint_readings_kg": row.get("joint_readings_kg")}
        return self

    def _with_known(self, row: dict, unloaded: str | None = None) -> dict:
        """A predict row times read_known's gain (the row as it is without one). unloaded: the
        unloaded_key of the run the row was read against. Against the known run's own unloaded
        run, a drive error moves the known reading as it moves this one (the same currents,
        scaled alike): the gain takes out their common part, and the drive part of the std is
        what is left, the slopes' difference (this reading's slope less the known reading's
        times mass / reading)."""
        k = getattr(self, "known_", None)
        if k is None:
            return row
        g = k["gain"]
        parts = {n: v * g for n, v in row.get("mass_std_parts_kg", {"network": row["mass_std_kg"]}).items()}
        drive = row.get("drive")
        if drive is not None and k["drive_slope"] is not None and unloaded is not None and unloaded == k["unloaded"]:
            left = np.asarray(drive["slope_kg"]) - row["mass_kg"] / k["reading_kg"] * np.asarray(k["drive_slope"])
            parts["drive"] = drive["mass_std_kg"] = abs(g) * self._drive_std(left, np.asarray(drive["seen_error"]))
            drive["method"] += "; less its part common with the known run's reading"
        if row.get("joint_readings_kg") is not None and k.get("joint_readings_kg") is not None:
            # each joint left out of both readings: the gain takes out what the joints share
            parts["joints"] = joint_spread(k["mass_kg"] * np.asarray(row["joint_readings_kg"])
                                           / np.asarray(k["joint_readings_kg"]))
        mass = row["mass_kg"] * g
        parts["known_run"] = abs(mass) * k["relative_std"]
        row.update(mass_kg=float(mass), mass_std_kg=in_quadrature(parts),
                   mass_std_parts_kg=parts, known_gain=float(g))
        return row

    @one_torch_thread
    def predict(self, recordings: list[Recording], names=None, unloaded: Recording | None = None,
                unloaded_is_training: bool = False) -> list[dict]:
        """unloaded: for a model that takes the torque difference, the unloaded run of the
        recordings' trajectory (default: the one kept from training). unloaded_is_training:
        it is (a part of) the training set's own, which a calibration does not rescale."""
        if not hasattr(self, self.fitted_attr):
            raise NotFittedError(f"{type(self).__name__} is not fitted yet; call fit(...) or load a checkpoint.")
        # which unloaded run the rows are read against matters only to a known gain (_with_known)
        known = getattr(self, "known_", None) is not None
        key = unloaded_key(None if unloaded_is_training else unloaded) if known else None
        scale = getattr(self, "current_scale_", None)
        braking = getattr(self, "current_braking_scale_", None)
        if scale is not None:
            recordings = [with_current_scale(r, scale, braking) for r in recordings]
            if unloaded is not None and not unloaded_is_training:
                unloaded = with_current_scale(unloaded, scale, braking)
        out = []
        for k, r in enumerate(recordings):
            self._check_robot(r)
            x, measured = self._run_windows_and_currents(r, unloaded)
            m, s = self._predict_windows(x)
            joints = self._joint_readings(x)
            warn = []
            lo, hi = self.summary_["load_range_kg"]
            if not lo - 0.05 * (hi - lo) <= m <= hi + 0.05 * (hi - lo):
                warn.append(f"the predicted mass {m:.3g} kg is outside the trained load range {lo:g}-{hi:g} kg; "
                            "the network extrapolates.")
            stats = self.x_stats_
            z = np.zeros(1) if stats is None else np.abs((x.mean(axis=(0, 2)) - stats.mean) / stats.std)
            if z.max() > OUT_OF_RANGE:
                c = self._channel_names()[int(np.argmax(z))]
                warn.append(f"signal {c} is {z.max():.1f} training std away from what the model was trained on.")
            warn += payload_com_warning(self.summary_, self.model_name)
            other = getattr(self, "_feature_robot", None)
            if other is not None and other != self.robot_:
                how = ("its least squares alone (the correction it learned there is left out)"
                       if getattr(getattr(self, "net_", None), "correct", True) is False else "its payload regressor")
                warn.append(f"the model was trained on {self.robot_} and reads {other} through {how}: its std "
                            "was validated on the training robot only"
                            + ("; it carries how far the joints disagree on the mass (joints in "
                               "mass_std_parts_kg)." if joints is not None else "."))
            std = s * self.std_scale_
            row = {"file": None if names is None else str(names[k]), "mass_kg": m, "mass_std_kg": std,
                   "model": self.model_name, "robot": self.robot_, "windows": int(x.shape[0]), "warnings": warn}
            if unloaded is not None and not unloaded_is_training:
                drive = self._drive_part(x, unloaded, m, measured)
                if drive is not None:
                    parts = {"network": std, "drive": drive["mass_std_kg"]}
                    if drive["unloaded_noise_kg"] is not None:
                        parts["unloaded_run"] = drive["unloaded_noise_kg"]
                    row["mass_std_kg"] = in_quadrature(parts)
                    row["mass_std_parts_kg"] = parts
                    row["drive"] = drive
                    warn += drive.pop("warnings")
            if joints is not None:
                parts = dict(row.get("mass_std_parts_kg") or {"network": std})
                parts["joints"] = joint_spread(joints)
                row.update(mass_std_kg=in_quadrature(parts), mass_std_parts_kg=parts,
                           joint_readings_kg=[float(v) for v in joints])
            out.append(with_uncertain_warning(self._with_known(row, key)))
        self.last_ = out
        self.mass_, self.mass_std_ = out[-1]["mass_kg"], out[-1]["mass_std_kg"]
        return out

    def _drive_part(self, x: np.ndarray, unloaded: Recording, mass: float, measured=None) -> dict | None:
        """An unloaded run that is not the training set's may come from another drive, whose torque
        per ampere the network cannot know: it reads currents (or a torque difference)
        scaled by the drive's ratio to the training one. Along the training trajectory,
        that ratio shows in the unloaded currents (the same motion, so the same torque
        but for friction): per joint the least-squares scale rho of the given run's
        current on the training run's. Each joint's 1 / rho - 1 is taken as a possible
        drive error of that size, moved to the mass through the network (a 1 % scale of
        that joint's currents in the run's windows x, _scaled_windows of their measured part;
        every joint in
        one pass), and the parts added in quadrature. On another trajectory the
        catalog's per-joint uncertainty of the torque per ampere stands in for it, as
        for TS without a calibration (and on another robot, use_robot, whose run is not the
        training run's motion). Where a calibration moved the currents (use_calibration), each
        joint it moved carries its error (the relative std of the ratio it applied, the
        calibration's and the training scale's, current_scale_std_, with their correlations,
        current_scale_terms_), as TS's std carries a calibration's: along the training
        trajectory in quadrature with the ratio, which through the calibration reads what else
        the arm does otherwise than the training one (friction, noise); elsewhere instead of
        the catalog's figure, which is the drive's and which the calibration measured. There a
        joint it left open keeps its currents, and where the calibration still knows that
        joint's scale better than the catalog, how far it is from the training one
        (current_scale_open_) is that joint's error; on another robot every joint takes the
        calibration's estimate and its error (use_calibration). For a model that reads the torque
        difference (needs_unloaded), unloaded_noise_kg: the given unloaded run's own noise and
        drift through the network. Every reading against that run shares them (and so does a
        calibration made on it), and the network's std, calibrated on readings against the
        training run, does not hold them. What the model leaves in the torque difference
        (_residual_blocks) is added over one time block at a time, as TS's std reads its time
        blocks; the changes' squares sum to the reading's variance from both runs' noise, half
        of it the unloaded run's. None without a training unloaded run or a robot to take the
        catalog from."""
        ref = self._reference_unloaded()
        name = getattr(self, "_feature_robot", None) or self.robot_
        if ref is None or name is None:
            return None
        spec = get_robot(name)
        n = self.dof_
        rho, err, how = None, np.full(n, drive_prior(spec)), "catalog prior"
        if name == self.robot_:  # another robot's unloaded run is not the training run's motion
            try:
                u_ref, u_new, _ = prepare_pair(ref, unloaded, DRIVE_SIGNAL)
                a, b = u_ref.current, u_new.current
                den = np.einsum("ij,ij->j", a, a)
                rho = np.where(den > 0, np.einsum("ij,ij->j", a, b) / np.where(den > 0, den, 1.0), 1.0)
                err = np.where(rho > 0, 1.0 / np.where(rho > 0, rho, 1.0) - 1.0, drive_prior(spec))
                how = "unloaded-current ratio"
            except PayloadIDError:
                pass
        cal_std = getattr(self, "current_scale_std_", None)
        seen_err = err
        if cal_std is not None and rho is not None:
            # along the training trajectory the ratio, through the calibration, reads what else this arm
            # does otherwise than the training one (friction, noise), which the network reads as it reads
            # a drive: it stays, and each joint the calibration moved adds the calibration's error
            err = np.where(err < 0, -1.0, 1.0) * np.hypot(err, cal_std)
        elif cal_std is not None:
            # no ratio (another trajectory or robot): the catalog's figure is the drive's, which the
            # calibration measured on the joints it determined; their error is the calibration's (its
            # terms), and a joint it left open takes its estimate of it where better known than the catalog
            own, known = self.current_scale_own_, np.isfinite(self.current_scale_open_)
            err = np.where(known, np.nan_to_num(self.current_scale_open_), err)
            seen_err = np.where(own, 0.0, err)
            err = np.where(own, cal_std, err)
            catalog = ~own & ~known  # the joints left with the catalog's figure
        step = 0.01
        slope = np.zeros(n)  # d mass / d (relative scale of joint j's currents)
        joints = np.flatnonzero(err != 0)
        scaled = [self._scaled_windows(x, np.where(np.arange(n) == j, 1 + step, 1.0), measured) for j in joints]
        noisy = self._residual_blocks(x) if self.needs_unloaded else []
        read = self._predict_many(scaled + noisy)
        for j, (m, _) in zip(joints, read):
            slope[j] = (m - mass) / step
        noise = None
        if noisy:  # the unloaded run's share: half the residual's (one arm, one trajectory: their noise alike)
            noise = float(np.sqrt(0.5 * sum((m - mass) ** 2 for m, _ in read[len(joints):])))
        parts = slope * err  # each joint's, its calibration's error taken alone
        std = self._drive_std(slope, seen_err)
        warn = []
        if rho is None and cal_std is None:
            warn.append(f"the unloaded run is not of the training trajectory, so the drive cannot be compared with "
                        f"the training one: the std includes the catalog's {drive_prior(spec):.0%} per joint on the "
                        f"torque per ampere; {CALIBRATE}")
        elif rho is None:
            left = ", ".join(str(j + 1) for j in np.flatnonzero(catalog))
            how = "calibration" + (f"; {how} on joint(s) {left}" if left else "")
            open_part = float(np.sqrt(np.sum((slope * seen_err)[catalog] ** 2)))
            if open_part > 0.01 * max(mass, 1e-9):
                warn.append(f"the calibration leaves the torque per ampere of joint(s) {left} open and the unloaded "
                            f"run is not of the training trajectory: the std includes the catalog's "
                            f"{drive_prior(spec):.0%} on them ({open_part:.3g} kg).")
        elif cal_std is not None:
            how = f"{how} and the calibration"
        elif std > 0.01 * max(mass, 1e-9) and np.max(np.abs(err)) > DRIVE_WARN:
            j = int(np.argmax(np.abs(err)))
            if self.summary_.get("twin_drive") == "calibration":  # sim2real: the twin ran with a calibration's drive
                warn.append(f"the unloaded run's currents differ from the twin's along the same trajectory by "
                            f"{err[j]:+.1%} on joint {j + 1}; the twin ran with the calibration's torque per ampere, "
                            f"so its friction or drive misses this robot's there. The std includes it ({std:.3g} kg).")
            else:
                warn.append(f"the unloaded run's currents differ from the training set's along the same trajectory by "
                            f"{err[j]:+.1%} on joint {j + 1}: another drive than the training one? The std includes "
                            f"it ({std:.3g} kg); {CALIBRATE}")
        return {"method": how, "current_ratio": None if rho is None else [float(x) for x in rho],
                "scale_error": [float(x) for x in err], "mass_parts_kg": [float(x) for x in parts],
                "slope_kg": [float(x) for x in slope], "seen_error": [float(x) for x in seen_err],
                "mass_std_kg": std, "unloaded_noise_kg": noise, "warnings": warn}

    def _drive_std(self, slope: np.ndarray, seen_err: np.ndarray) -> float:
        """The drive part of a reading's std from its slopes d mass / d (relative scale of each
        joint's currents): the unloaded run's differences joint by joint (seen_err), a
        calibration's errors as they come together (current_scale_terms_)."""
        terms = getattr(self, "current_scale_terms_", None) or []
        return float(np.sqrt(np.sum((slope * seen_err) ** 2) + sum(v * float(slope @ f) ** 2 for f, v in terms)))

    def _residual_blocks(self, x: np.ndarray) -> list[np.ndarray]:
        """A run's windows x with what the model leaves in its torque difference added over one
        time block each: one entry a block. Only the models that read an unloaded run's
        currents (needs_unloaded) have it."""
        raise NotImplementedError(f"{type(self).__name__} does not read an unloaded run's currents.")

    def _drive_reference(self, recordings, unloaded: int | None) -> dict | None:
        """The training set's unloaded run's (unloaded: its index) positions, velocities and
        current, kept to compare the drive of an unloaded run given to predict with (None: no
        such run)."""
        if unloaded is None or not all(s in recordings[unloaded].signals for s in UNLOADED_SIGNALS):
            return None
        return unloaded_signals(recordings[unloaded])

    def _reference_unloaded(self) -> Recording | None:
        """The training set's unloaded run (its drive), where training had one."""
        d = getattr(self, "drive_reference_", None)
        return None if d is None else unloaded_recording_of(d, self.robot_)

    def _scaled_windows(self, x: np.ndarray, scale: np.ndarray, measured=None) -> np.ndarray:
        """A run's windows x as another drive would log them, each joint's currents times scale:
        the channels that are a joint's current times a constant (_current_channels) moved by
        scale - 1 times their measured part (measured, _run_windows_and_currents; None: x, for
        a channel that is the current alone). The windows are linear in the currents
        (filters, and alignment by the positions), so this equals the windows of a run whose
        currents are scaled (tests/test_neural.py)."""
        cur = x if measured is None else measured
        out = x.copy()
        for j, chans in enumerate(self._current_channels()):
            out[:, chans, :] += (scale[j] - 1.0) * cur[:, chans, :]
        return out

    def _current_channels(self) -> list[list[int]]:
        """Per joint, the input channels that are its current (any of CURRENT_SIGNALS)."""
        names = self._channel_names()
        return [[k for k, c in enumerate(names) if c in {f"{s}[{j + 1}]" for s in CURRENT_SIGNALS}]
                for j in range(self.dof_)]

    def result(self) -> dict:
        self._check_fitted()
        return {"method": self.model_name, "family": "neural", "training": dict(self.summary_),
                "last_prediction": getattr(self, "last_", None)}

    # ---- checkpoint ---------------------------------------------------------------------
    def save(self, path) -> None:
        torch.save(self.checkpoint(), str(path))

    def checkpoint(self) -> dict:
        """Everything load() needs, as plain types and tensors."""
        self._check_fitted()
        return {"kind": "payloadid neural", "schema_version": CHECKPOINT_SCHEMA, "payloadid": __version__,
              "estimator": self.method, "settings": self.get_params(deep=False), "model": self.model_name,
              "model_settings": self._model_settings(), "state": self.net_.state_dict(),
              "signals": list(self.signals_), "dof": self.dof_, "window": self.window_.to_dict(),
              "reference": self.reference_.to_dict(), "x_norm": self.x_norm_.to_dict(),
              "x_stats": self.x_stats_.to_dict(),
              "y_norm": {"mean": float(self.y_norm_.mean), "std": float(self.y_norm_.std)},
              "std_scale": self.std_scale_, "output_fit": list(self.output_fit_), "summary": self.summary_,
              "history": self.history_, "robot": self.robot_, "channels": self.channels_, "model_extra": self.model_extra_,
              "drive_reference": None if getattr(self, "drive_reference_", None) is None else
              {k: np.asarray(v).tolist() for k, v in self.drive_reference_.items()}, **self._extra_state()}

    @staticmethod
    def load(path) -> "NeuralEstimator":
        from payloadid.identification.base import REGISTRY
        import importlib

        for mod in ("physics", "variable_k"):  # they register physics_fno, pinn and fno_ffnn_vk
            importlib.import_module(f"payloadid.neural.{mod}")

        p = Path(path)
        try:
            ck = torch.load(str(p), map_location="cpu", weights_only=True)
        except FileNotFoundError:
            raise PayloadIDError(f"{p} does not exist.") from None
        except Exception as e:  # noqa: BLE001  (a truncated or foreign file; torch raises many kinds)
            raise PayloadIDError(f"{p}: not a payloadid model checkpoint ({type(e).__name__}).") from None
        if not isinstance(ck, dict) or ck.get("kind") != "payloadid neural":
            raise PayloadIDError(f"{p}: not a payloadid model checkpoint.")
        if ck.get("schema_version", 0) > CHECKPOINT_SCHEMA:
            raise PayloadIDError(f"{p}: checkpoint schema {ck['schema_version']} is newer than this payloadid reads.")
        return REGISTRY.get(ck.get("estimator"), NeuralEstimator).from_checkpoint(ck)

    @classmethod
    def from_checkpoint(cls, ck: dict) -> "NeuralEstimator":
        est = cls(**ck["settings"])
        ref = Reference.from_dict(ck["reference"])
        win = WindowConfig(**ck["window"])
        est.model_extra_ = dict(ck.get("model_extra", {}))
        net = build_model(ck["model"], channels=ck["channels"], length=win.length, **ck["model_settings"],
                          **est.model_extra_)
        try:
            net.load_state_dict(ck["state"])
        except RuntimeError:  # the model's parts changed since it was saved (missing or unexpected weights)
            raise PayloadIDError(f"the checkpoint's {ck['model']} network does not match this payloadid's "
                                 f"(saved by payloadid {ck.get('payloadid', 'unknown')}); retrain it.") from None
        net.eval()
        est.net_, est.signals_, est.reference_, est.window_, est.dof_ = net, tuple(ck["signals"]), ref, win, ck["dof"]
        est.x_norm_ = Normaliser.from_dict(ck["x_norm"])
        # the training windows' channel statistics; a checkpoint from before them kept only the
        # normaliser, which for a network that reads its channels in their units is none (0, 1)
        st = ck.get("x_stats") or (ck["x_norm"] if est.normalise_inputs else None)
        est.x_stats_ = None if st is None else Normaliser.from_dict(st)
        est.y_norm_ = Normaliser(np.float32(ck["y_norm"]["mean"]), np.float32(ck["y_norm"]["std"]))
        est.std_scale_, est.summary_, est.history_, est.robot_ = ck["std_scale"], ck["summary"], ck["history"], ck["robot"]
        est.output_fit_ = tuple(ck.get("output_fit", (0.0, 1.0)))  # a checkpoint from before it: as trained
        est.channels_ = ck["channels"]
        d = ck.get("drive_reference")  # absent in checkpoints from before it was kept
        est.drive_reference_ = None if d is None else {k: np.asarray(v) for k, v in d.items()}
        est._load_extra(ck)
        return est

    # ---- export -------------------------------------------------------------------------
    exports_onnx = True  # one network, one graph

    def export_onnx(self, path, run_outputs: bool = False) -> float:
        """ONNX with input x (batch, channels, time), normalised inside, outputs mass and
        mass_std (kg, calibrated) a window; run_outputs: also run_mass and run_mass_std (1,),
        the batch read as one run's windows, as predict reads a run (_Deployed; not by default:
        ONNX Runtime runs every node of a graph whichever outputs are asked for, and one
        window then costs 1.4x as long, docs/BENCHMARKS.md). Returns the largest |ONNX
        Runtime - PyTorch| on test input."""
        import warnings

        import onnxruntime as ort

        self._check_fitted()
        wrapped = _Deployed(self, run_outputs).eval()  # eval: export puts back the mode it found (BatchNorm would then train)
        x = torch.randn(3, self.channels_, self.window_.length) * torch.from_numpy(self.x_norm_.std)[None, :, None] \
            + torch.from_numpy(self.x_norm_.mean)[None, :, None]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            torch.onnx.export(wrapped, (x,), str(path), input_names=["x"],
                              output_names=list(GRAPH_OUTPUTS[:4 if run_outputs else 2]),
                              dynamic_axes={"x": {0: "batch"}, "mass": {0: "batch"}, "mass_std": {0: "batch"}},
                              dynamo=False)
        sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        got = sess.run(None, {"x": x.numpy()})
        with torch.no_grad():
            want = wrapped(x)
        return float(max(np.abs(g - w.numpy()).max() for g, w in zip(got, want)))

    def graph_latency(self, rec: Recording, unloaded: Recording | None = None, reps: int = 200) -> float:
        """Seconds one window of rec takes in the graph export_onnx writes, on ONNX Runtime with
        one thread: the median of reps runs after 5 to warm up (the deployed model's latency;
        benchmarks/bench_onnx.py times it in turns against other graphs). NaN for a model that
        is not one graph (exports_onnx False)."""
        import tempfile

        import onnxruntime as ort

        if not self.exports_onnx:
            return float("nan")
        x = self.graph_input(rec, unloaded)[:1]  # (1, channels, time)
        so = ort.SessionOptions()
        so.intra_op_num_threads, so.inter_op_num_threads = 1, 1
        with tempfile.TemporaryDirectory() as d:
            self.export_onnx(Path(d) / "model.onnx")
            sess = ort.InferenceSession(str(Path(d) / "model.onnx"), so, providers=["CPUExecutionProvider"])
        for _ in range(5):
            sess.run(None, {"x": x})
        times = []
        for _ in range(reps):
            t0 = time.perf_counter()
            sess.run(None, {"x": x})
            times.append(time.perf_counter() - t0)
        return float(np.median(times))


def deployed_forward(net: torch.nn.Module, x: torch.Tensor) -> torch.Tensor:
    """net(x) as a deployed (exported) network computes it: its forward_export where it has
    one (the same outputs in the layout an exported graph runs fastest), else forward."""
    return net.forward_export(x) if hasattr(net, "forward_export") else net(x)


class ExportedNetwork(torch.nn.Module):
    """A bare network as its export computes it (deployed_forward), to export or time alone."""

    def __init__(self, net: torch.nn.Module):
        super().__init__()
        self.net = net

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return deployed_forward(self.net, x)


GRAPH_OUTPUTS = ("mass", "mass_std", "run_mass", "run_mass_std")  # the exported graph's, in order


class _Deployed(torch.nn.Module):
    """The network with its normalisers and std calibration: mass and mass_std of each window
    (a row); with run_outputs also run_mass and run_mass_std of the batch read as one run's
    windows (every predict_hop samples, graph_input), as _predict_many reads a run: the
    windows' mean (for physics_fno plus what its least squares over the whole run adds), the
    std from the windows' variances and their spread. A batch of windows from several runs
    has no run_mass of its own; mass and mass_std are what it reads."""

    def __init__(self, est: NeuralEstimator, run_outputs: bool = False):
        super().__init__()
        self.net = est.net_
        self.normalise = est.normalise_inputs  # physics_fno takes its channels in their units
        self.run_outputs = bool(run_outputs)
        self.run_ls = self.run_outputs and est._reads_run_least_squares(est.net_)
        self.register_buffer("x_mean", torch.from_numpy(est.x_norm_.mean)[None, :, None])
        self.register_buffer("x_std", torch.from_numpy(est.x_norm_.std)[None, :, None])
        a, b = est.output_fit_
        # the output's line folded into the de-normalisation: mass = a + b (out y_std + y_mean)
        self.y_mean, self.y_std = a + b * float(est.y_norm_.mean), b * float(est.y_norm_.std)
        self.scale = float(est.std_scale_)

    def forward(self, x):  # (batch, channels, time) -> (batch,), (batch,) [, (1,), (1,) with run_outputs]
        x = (x - self.x_mean) / self.x_std if self.normalise else x
        if self.run_outputs:
            return self._with_run(x)
        if hasattr(self.net, "export_mass"):  # its own line folded in (physics_fno)
            mass, log_var = self.net.export_mass(x, self.y_mean, self.y_std)
        else:
            out = deployed_forward(self.net, x)  # (batch, 2)
            mass, log_var = out[:, 0] * self.y_std + self.y_mean, out[:, 1]
        return mass, self._std(log_var)

    def _std(self, log_var: torch.Tensor) -> torch.Tensor:  # (batch,) -> (batch,)
        """The calibrated std of the normalised log variance: sqrt(exp(v) y_std^2) x scale, as one
        exponential of v / 2 (two operations fewer than the square root)."""
        return torch.exp(log_var.clamp(-12, 8) * 0.5) * (abs(self.y_std) * self.scale)

    def _with_run(self, x: torch.Tensor):  # (windows, channels, time) -> (batch,), (batch,), (1,), (1,)
        if self.run_ls:
            out, shift = self.net.forward_export_run(x)  # (batch, 2), ()
        else:
            out, shift = deployed_forward(self.net, x), 0.0
        mass, std = out[:, 0] * self.y_std + self.y_mean, self._std(out[:, 1])
        run = mass.mean() + shift * self.y_std
        spread = ((mass - mass.mean()) ** 2).mean()  # windows of one run share its noise: not divided down
        return mass, std, run.reshape(1), torch.sqrt((std * std).mean() + spread * self.scale ** 2).reshape(1)


ESTIMATORS = {}
for _name in ("fno", "fno_ffnn", "ffnn", "fcn", "fada_fno", "fada_fno_cnn"):  # physics_fno: neural.physics
    _cls = type(f"{_name.upper().replace('_', '')}Estimator", (NeuralEstimator,), {"default_model": _name,
                                                                                  "__module__": __name__})
    ESTIMATORS[_name] = register(_name, "neural")(_cls)
    globals()[_cls.__name__] = _cls
