"""From recordings to what the identifiers regress on: states, accelerations and torques.

Order: uniform clock (and alignment for a pair) -> smoothing -> accelerations by central
differences of the smoothed velocity (through the same filter as the current, so that the
regression compares like with like) -> trimming of start/stop transients
and filter edges -> decimation to about `decimate_to` x the cut-off, so that residuals of
the low-passed signals are close to white and least-squares standard errors stay honest.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from payloadid.errors import PayloadIDError
from payloadid.recording.record import Recording
from payloadid.signal.align import align_pair, resample, too_few, trim
from payloadid.signal.filters import FILTERS, central_difference, smooth


@dataclass(frozen=True)
class SignalConfig:
    filter: str = "butterworth"  # butterworth (seed 2) | moving_average (seed 1) | rloess (seed 2) | none
    cutoff: float = 10.0  # Hz, Butterworth
    window: int = 5  # samples, moving average
    span: int = 25  # samples, RLOESS
    trim: float = 0.5  # s dropped at each end
    rate: float | None = None  # Hz of the uniform clock; None: the recording's median rate
    decimate_to: float | None = 2.0  # sample at about this multiple of the cut-off (2: uncorrelated noise); None: all
    current: str = "current"  # which current signal is the torque source
    max_misalignment: float = 0.05  # rad RMS after alignment; beyond it the runs are different trajectories
    rest_speed: float = 0.01  # rad/s: all joints slower than this for `rest_min` s is a rest
    rest_min: float = 0.1  # s
    guard: float | None = None  # s dropped around a rest's start/end and a gap; None: 3 / cutoff
    gap_factor: float = 3.0  # a time step longer than this many median steps is a gap

    def __post_init__(self):
        if self.filter not in FILTERS:
            raise PayloadIDError(f"unknown filter {self.filter!r}; choose one of {', '.join(FILTERS)}.")
        if self.cutoff <= 0 or self.trim < 0:
            raise PayloadIDError("signal cutoff must be positive and trim not negative.")
        if self.rest_speed < 0 or self.rest_min < 0 or (self.guard is not None and self.guard < 0):
            raise PayloadIDError("signal rest_speed, rest_min and guard must not be negative.")
        if not self.gap_factor > 1:
            raise PayloadIDError(f"signal gap_factor must be above 1, got {self.gap_factor}.")
        if self.current not in ("current", "control_current", "current_target"):
            raise PayloadIDError(f"signal current must be current, control_current or current_target, "
                                 f"not {self.current!r}.")

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def guard_s(self) -> float:
        return 3.0 / self.cutoff if self.guard is None else self.guard


def brakes(current, qd) -> np.ndarray:
    """(N, nv) bool: where the current brakes the joint (current x velocity < 0)."""
    return current * qd < 0


def drive_torque(current, qd, gains, braking=None) -> np.ndarray:
    """Joint torque (N, nv) from current (N, nv): gains (N.m/A) where the current drives the
    joint, times braking (the drive's braking ratio per joint, None: 1) where it brakes. A
    gearbox loses in one direction of the power flow what it does not in the other, so one
    torque per ampere per joint fits only half the samples."""
    tau = current * np.asarray(gains, float)
    if braking is None:
        return tau
    return np.where(brakes(current, qd), tau * np.asarray(braking, float), tau)


def braking_part(current, qd, torque) -> np.ndarray:
    """torque (N, nv) where the current brakes the joint, 0 elsewhere: what a relative change of
    the braking ratio multiplies."""
    return np.where(brakes(current, qd), torque, 0.0)


def drive_error(f, torque, braking_torque) -> np.ndarray:
    """How a calibration's error term f moves torques (N, nv), per unit of the error: torque x
    f where f has nv entries (the scales), plus braking_torque (braking_part) x f[nv:] where it
    has 2 nv (the braking ratios too, Calibration.drive_terms)."""
    nv = torque.shape[-1]
    f = np.asarray(f, float)
    out = torque * f[:nv]
    return out + braking_torque * f[nv:] if len(f) > nv else out


@dataclass
class Motion:
    """One run, prepared: samples (N,) and (N, nv) arrays."""
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    current: np.ndarray  # A, smoothed
    rate: float  # Hz after decimation
    noise: np.ndarray | None = None  # (nv,) A: the current's noise left in the smoothed signal

    def torque(self, gains, braking=None) -> np.ndarray:
        return drive_torque(self.current, self.qd, gains, braking)

    def select(self, idx) -> "Motion":
        """The samples idx (integer indices)."""
        return Motion(*(x.take(idx, 0) for x in (self.t, self.q, self.qd, self.qdd, self.current)), self.rate,
                      self.noise)


def _needed(cfg: SignalConfig) -> list[str]:
    return ["q", "qd", cfg.current]


def _required(rec: Recording, cfg: SignalConfig):
    for s in ("q", "qd", cfg.current):
        rec[s]  # raises one sentence naming the recording


def gaps(rec: Recording, factor: float) -> list[tuple[float, float]]:
    """(start, end) times of steps longer than factor x the median step (dropped or corrupt rows)."""
    dt = np.diff(rec.t)
    if len(dt) < 2:
        return []
    k = np.flatnonzero(dt > factor * np.median(dt))
    return [(float(rec.t[i]), float(rec.t[i + 1])) for i in k]


def usable(t: np.ndarray, qd: np.ndarray, cfg: SignalConfig, gap_list=()) -> np.ndarray:
    """Rows fit to regress on: not at rest (every joint slower than rest_speed for rest_min),
    not within `guard` of a rest's start or end (a velocity step there rings through the
    filter and the differentiation), not within `guard` of a gap in the log."""
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    still = np.all(np.abs(qd) < cfg.rest_speed, axis=1)
    ok = np.ones(len(t), bool)
    edges = [g for gap in gap_list for g in gap]
    # runs of `still` at least rest_min long
    d = np.diff(np.concatenate([[0], still.astype(int), [0]]))
    for a, b in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)):
        if (b - a) * dt >= cfg.rest_min:
            ok[a:b] = False
            edges += [t[a], t[b - 1]]
    g = cfg.guard_s
    for e in edges:
        ok &= ~((t >= e - g) & (t <= e + g))
    for a, b in gap_list:
        ok &= ~((t > a) & (t < b))
    return ok


def _noise(raw, smoothed, keep, rate, cfg) -> np.ndarray:
    """Noise of the smoothed current: the raw minus smoothed spread, scaled to the filter's
    bandwidth (white noise through a low-pass of cut-off fc keeps 2 fc / rate of its variance)."""
    rows = keep if keep.sum() > 10 else slice(None)
    hf = np.std(np.ascontiguousarray((raw - smoothed)[rows].T), axis=1)  # along contiguous rows: several times faster
    band = min(1.0, 2 * cfg.cutoff / rate) if cfg.filter == "butterworth" else 1.0
    return hf * np.sqrt(band)


def _motion(rec: Recording, cfg: SignalConfig, valid: np.ndarray | None = None) -> Motion:
    rate = rec.rate
    f = lambda x: smooth(x, rate, cfg.filter, cfg.cutoff, cfg.window, cfg.span)  # noqa: E731
    nv = rec.dof
    both = f(np.hstack([rec["q"], rec["qd"], rec[cfg.current]]))  # one filter pass for all three
    q, qd, cur = both[:, :nv], both[:, nv:2 * nv], both[:, 2 * nv:]
    qdd = central_difference(qd, 1.0 / rate)  # of the smoothed velocity: filtered once, like the current
    keep = (rec.t >= rec.t[0] + cfg.trim) & (rec.t <= rec.t[-1] - cfg.trim)
    if valid is not None:
        keep &= valid
    m = Motion(rec.t, q, qd, qdd, cur, rate, _noise(rec[cfg.current], cur, keep, rate, cfg))
    step = 1
    if cfg.decimate_to and cfg.filter == "butterworth":
        step = max(1, int(rate // (cfg.decimate_to * cfg.cutoff)))
    idx = np.flatnonzero(keep)[::step]
    src = rec.meta.get("source", "recording")
    if len(idx) < 20:
        raise PayloadIDError(f"too little excitation in {src}: only {len(idx)} samples remain after trimming "
                             f"{cfg.trim:g} s at each end and dropping rests, gaps and the rows next to them.")
    if keep.sum() < 0.25 * len(keep):
        raise PayloadIDError(f"too little excitation in {src}: only {keep.sum() / rate:.1f} s of "
                             f"{len(keep) / rate:.1f} s are usable (the rest is at rest, in gaps of the log or next "
                             "to them).")
    out = m.select(idx)
    out.rate = rate / step
    return out


def prepare(rec: Recording, cfg: SignalConfig | None = None) -> Motion:
    """One run on a uniform clock, smoothed, differentiated, trimmed."""
    cfg = cfg or SignalConfig()
    _required(rec, cfg)
    too_few(rec, 10)  # as a pair's alignment asks
    r = resample(rec, cfg.rate, signals=_needed(cfg))
    return _motion(r, cfg, usable(r.t, r["qd"], cfg, gaps(rec, cfg.gap_factor)))


def prepare_pair(unloaded: Recording, loaded: Recording, cfg: SignalConfig | None = None):
    """Unloaded and loaded runs of one trajectory, aligned sample by sample.
    Returns (unloaded Motion, loaded Motion, alignment info)."""
    cfg = cfg or SignalConfig()
    _required(unloaded, cfg)
    _required(loaded, cfg)
    u, lo, info = align_pair(unloaded, loaded, cfg.rate, cfg.max_misalignment, _needed(cfg))
    shift = info["lag_s"]  # loaded time t maps to t - shift on the unloaded clock
    g = gaps(unloaded, cfg.gap_factor) + [(a - shift, b - shift) for a, b in gaps(loaded, cfg.gap_factor)]
    valid = usable(u.t, u["qd"], cfg, g) & usable(lo.t, lo["qd"], cfg)
    info["usable_s"] = float(valid.sum() / u.rate)
    return _motion(u, cfg, valid), _motion(lo, cfg, valid), info


def split_halves(unloaded: Recording, loaded: Recording, cfg: SignalConfig | None = None):
    """Align a pair, then cut it in two halves in time: ((U1, L1), (U2, L2)) as recordings,
    for calibrating on one half and identifying on the other."""
    cfg = cfg or SignalConfig()
    u, lo, _ = align_pair(unloaded, loaded, cfg.rate, cfg.max_misalignment)
    h = u.n_samples // 2
    cut = lambda r, s: Recording(r.t[s], {k: v[s] for k, v in r.signals.items()}, dict(r.meta), [])  # noqa: E731
    return (cut(u, slice(0, h)), cut(lo, slice(0, h))), (cut(u, slice(h, None)), cut(lo, slice(h, None)))


__all__ = ["Motion", "SignalConfig", "gaps", "prepare", "prepare_pair", "split_halves", "trim", "usable"]
