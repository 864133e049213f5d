"""Recordings to tensors: every run aligned to a reference run of the same trajectory, then
cut into windows (batch, channels, time) at the same phases of the trajectory.

Channels are named: signal x joint, the signal sets of seed 2 Table 5 (three, six or nine
signals per joint; 54 channels for nine on six joints). Splits are by recording, never by
sample within one (the papers' 8:2 row split puts neighbouring samples of one run on both
sides).
"""

from __future__ import annotations

import csv
import hashlib
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from payloadid.errors import PayloadIDError
from payloadid.recording.record import SIGNALS, Recording
from payloadid.signal.align import find_lag, resample

# Seed 2 Table 5 is a figure; our reading: three = the actual signals, six = those and the
# controller's currents and torque, nine = every signal a UR controller gives.
SIGNAL_SETS = {
    3: ("q", "qd", "current"),
    6: ("q", "qd", "current", "control_current", "current_target", "torque_target"),
    9: SIGNALS,
}
MOVING = 0.01  # rad/s: the reference's motion starts where a joint is faster than this
MAX_MISALIGNMENT = 0.05  # rad RMS after alignment: beyond it, another trajectory


@dataclass(frozen=True)
class WindowConfig:
    length: int = 512  # samples per window
    hop: int = 32  # samples between training windows
    predict_hop: int = 64  # samples between the windows averaged for one prediction
    rate: float | None = None  # Hz; None: the reference run's median rate

    def __post_init__(self):
        if self.length < 16 or self.hop < 1 or self.predict_hop < 1:
            raise PayloadIDError("window length must be at least 16 samples and the hops at least 1.")
        if self.rate is not None and not self.rate > 0:
            raise PayloadIDError(f"window rate must be positive, got {self.rate}.")

    def to_dict(self) -> dict:
        return asdict(self)


def signal_set(recs: list[Recording], which) -> tuple[str, ...]:
    """'auto': the largest set every recording has; 3, 6 or 9: that set (one sentence if missing)."""
    if which == "auto":
        for k in (9, 6, 3):
            if all(all(s in r.signals for s in SIGNAL_SETS[k]) for r in recs):
                return SIGNAL_SETS[k]
        which = 3
    k = int(which)
    if k not in SIGNAL_SETS:
        raise PayloadIDError(f"signals must be auto, 3, 6 or 9, not {which!r}.")
    for r in recs:
        miss = [s for s in SIGNAL_SETS[k] if s not in r.signals]
        if miss:
            raise PayloadIDError(f"{r.meta.get('source', 'a recording')} lacks signal(s) {', '.join(miss)} of the "
                                 f"{k}-signal set; use a smaller set (--signals 3).")
    return SIGNAL_SETS[k]


def channel_names(signals, dof: int) -> list[str]:
    return [f"{s}[{j + 1}]" for s in signals for j in range(dof)]


@dataclass
class Reference:
    """The positions of the run every other run is aligned to, on a uniform clock."""

    t: np.ndarray  # (N,) s from its first sample
    q: np.ndarray  # (N, dof)
    rate: float
    offsets: np.ndarray  # window starts (reference samples) used for training
    predict_offsets: np.ndarray

    def fingerprint(self) -> str:
        return hashlib.sha256(np.round(self.q[::10], 3).tobytes()).hexdigest()[:16]

    def to_dict(self) -> dict:
        return {"t": self.t.tolist(), "q": self.q.tolist(), "rate": self.rate, "offsets": self.offsets.tolist(),
                "predict_offsets": self.predict_offsets.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "Reference":
        return cls(np.asarray(d["t"]), np.asarray(d["q"]), float(d["rate"]), np.asarray(d["offsets"], int),
                   np.asarray(d["predict_offsets"], int))


def make_reference(rec: Recording, win: WindowConfig) -> Reference:
    rate = win.rate or rec.rate
    r = resample(rec, rate, signals=["q", "qd"] if "qd" in rec.signals else ["q"])
    qd = r["qd"] if "qd" in r.signals else np.gradient(r["q"], 1 / rate, axis=0)
    moving = np.where(np.abs(qd).max(1) > MOVING)[0]
    if moving.size == 0:
        raise PayloadIDError(f"{rec.meta.get('source', 'the reference run')} does not move.")
    s0, s1 = int(moving[0]), int(moving[-1])
    if s1 - s0 < win.length:
        raise PayloadIDError(f"{rec.meta.get('source', 'the reference run')} moves for {(s1 - s0) / rate:.2f} s, "
                             f"shorter than one window ({win.length} samples at {rate:g} Hz).")
    offs = np.arange(s0, s1 - win.length + 1, win.hop)
    poffs = np.arange(s0, s1 - win.length + 1, win.predict_hop)
    return Reference(r.t - r.t[0], r["q"], rate, offs, poffs)


def aligned(ref: Reference, rec: Recording, signals) -> tuple[np.ndarray, np.ndarray]:
    """The recording's channels on the reference clock: (N_ref, channels) and which reference
    samples it covers. The same cross-correlation of positions as the classical pair alignment."""
    src = rec.meta.get("source", "a recording")
    miss = [s for s in signals if s not in rec.signals]
    if miss:
        raise PayloadIDError(f"{src} lacks signal(s) {', '.join(miss)} the model was trained on.")
    if rec.dof != ref.q.shape[1]:
        raise PayloadIDError(f"{src} has {rec.dof} joints; the model was trained on {ref.q.shape[1]}.")
    for s in signals:
        if not np.all(np.isfinite(rec.signals[s])):
            raise PayloadIDError(f"{src}: signal {s} has NaN or infinite values.")
    r = resample(rec, ref.rate, signals=["q"])
    lag = find_lag(ref.q, r["q"])  # run sample k + lag matches reference sample k
    t_want = ref.t + r.t[0] + lag / ref.rate
    valid = (t_want >= rec.t[0]) & (t_want <= rec.t[-1])
    if valid.sum() < 16:
        raise PayloadIDError(f"{src} does not overlap the trajectory the model was trained on.")
    cols = [np.interp(t_want, rec.t, rec.signals[s][:, j]) for s in signals for j in range(rec.dof)]
    x = np.column_stack(cols)
    q = np.column_stack([np.interp(t_want, rec.t, rec.signals["q"][:, j]) for j in range(rec.dof)])
    moving = np.zeros_like(valid)
    if ref.offsets.size:
        moving[ref.offsets[0]:ref.offsets[-1]] = True
    m = valid & moving if (valid & moving).sum() > 16 else valid
    rms = float(np.sqrt(np.mean((q[m] - ref.q[m]) ** 2)))
    if rms > MAX_MISALIGNMENT:
        raise PayloadIDError(f"{src} is not a run of the trajectory the model was trained on: after alignment its "
                             f"positions differ by {rms:.3g} rad RMS (limit {MAX_MISALIGNMENT:g}).")
    return x, valid


def windows(ref: Reference, rec: Recording, signals, length: int, offsets=None) -> np.ndarray:
    """(n_windows, channels, length) at the reference offsets the recording covers."""
    x, valid = aligned(ref, rec, signals)
    offs = ref.offsets if offsets is None else offsets
    keep = [o for o in offs if valid[o:o + length].all() and o + length <= x.shape[0]]
    if not keep:
        raise PayloadIDError(f"{rec.meta.get('source', 'a recording')} is too short for one window of {length} "
                             f"samples ({length / ref.rate:.2f} s) on the trajectory the model was trained on.")
    return np.stack([x[o:o + length].T for o in keep]).astype(np.float32)


@dataclass
class Normaliser:
    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def fit(cls, x: np.ndarray, axis) -> "Normaliser":
        m = x.mean(axis=axis)
        s = x.std(axis=axis)
        return cls(np.asarray(m, np.float32), np.asarray(np.where(s > 1e-8, s, 1.0), np.float32))

    def to_dict(self) -> dict:
        return {"mean": np.asarray(self.mean).tolist(), "std": np.asarray(self.std).tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "Normaliser":
        return cls(np.asarray(d["mean"], np.float32), np.asarray(d["std"], np.float32))


def split_by_recording(n: int, share: float, seed: int, masses=None, min_loads: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Indices of training and validation recordings (at least one of each when n >= 2).
    With masses, every run of whole loads is held out: loads strictly between the lightest
    and the heaviest (so training keeps the range), spread evenly over them (errors differ
    across the range: a network drawn towards the mean errs most near the ends), as many as
    the share needs and at least min_loads (variable K: one in each load range it scores);
    with fewer than three loads, runs are drawn at random."""
    k = int(round(share * n)) if n >= 2 else 0
    k = min(max(k, 1 if n >= 2 else 0), n - 1) if n >= 2 else 0
    if masses is not None and n >= 2:
        masses = np.round(np.asarray(masses, float), 9)  # the same rounding as the estimator's _split_kind
        loads = np.unique(masses)
        inner = loads[1:-1]
        if inner.size:
            per_load = n / loads.size
            h = int(min(max(round(k / per_load), 1, int(min_loads)), inner.size))
            pick = inner[np.unique(np.round((np.arange(h) + 0.5) * inner.size / h - 0.5).astype(int))]
            held = np.flatnonzero(np.isin(masses, pick))
            return np.setdiff1d(np.arange(n), held), held
    idx = np.random.default_rng(seed).permutation(n)
    return np.sort(idx[k:]), np.sort(idx[:k])


def read_labels(folder: Path) -> list[tuple[Path, float, tuple | None]]:
    """labels.csv: file,mass_kg[,com_x_m,com_y_m,com_z_m], one row a recording in the folder."""
    p = folder / "labels.csv"
    rows = []
    try:
        lines = list(csv.DictReader(p.read_text().splitlines()))
    except OSError as e:
        raise PayloadIDError(f"{p}: cannot be read ({e}).") from None
    if not lines or "file" not in lines[0] or "mass_kg" not in lines[0]:
        raise PayloadIDError(f"{p}: needs a header with columns file and mass_kg.")
    seen: dict[Path, int] = {}
    for k, row in enumerate(lines, start=2):
        f = folder / (row.get("file") or "").strip()
        if not f.is_file():
            raise PayloadIDError(f"{p} line {k}: file {f.name!r} is not in {folder}.")
        if f in seen:  # one recording, one load: a second label would train on a contradiction
            raise PayloadIDError(f"{p} line {k}: file {f.name!r} is labelled already on line {seen[f]}.")
        seen[f] = k
        try:
            m = float(row["mass_kg"])
            com = tuple(float(row[c]) for c in ("com_x_m", "com_y_m", "com_z_m")) if row.get("com_x_m") else None
        except (TypeError, ValueError):
            raise PayloadIDError(f"{p} line {k}: mass_kg (and com_*_m) must be numbers.") from None
        if not np.isfinite(m) or m < 0:
            raise PayloadIDError(f"{p} line {k}: mass_kg must be a number of at least 0, got {row['mass_kg']!r}.")
        if com is not None and not np.all(np.isfinite(com)):
            raise PayloadIDError(f"{p} line {k}: com_x_m, com_y_m and com_z_m must be finite numbers.")
        rows.append((f, m, com))
    if not rows:
        raise PayloadIDError(f"{p}: no recordings listed.")
    return rows
