"""From recordings to what the identifiers regress on: states, accelerations and torques.

Order: uniform clock (and alignment for a pair) -> smoothing -> accelerations by central
differences of the smoothed velocity, smoothed again -> trimming of start/stop transients
and filter edges -> decimation to about `decimate_to` x the cut-off, so that residuals of
the low-passed signals are close to white and least-squares standard errors stay honest.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from payloadid.errors import PayloadIDError
from payloadid.recording.record import Recording
from payloadid.signal.align import align_pair, resample, trim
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

    def __post_init__(self):
        if self.filter not in FILTERS:
            raise PayloadIDError(f"unknown filter {self.filter!r}; choose one of {', '.join(FILTERS)}.")
        if self.cutoff <= 0 or self.trim < 0:
            raise PayloadIDError("signal cutoff must be positive and trim not negative.")
        if self.current not in ("current", "control_current", "current_target"):
            raise PayloadIDError(f"signal current must be current, control_current or current_target, "
                                 f"not {self.current!r}.")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class Motion:
    """One run, prepared: samples (N,) and (N, nv) arrays."""
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    current: np.ndarray  # A, smoothed
    rate: float  # Hz after decimation

    def torque(self, gains) -> np.ndarray:
        return self.current * np.asarray(gains, float)

    def select(self, idx) -> "Motion":
        return Motion(self.t[idx], self.q[idx], self.qd[idx], self.qdd[idx], self.current[idx], self.rate)


def _needed(cfg: SignalConfig) -> list[str]:
    return ["q", "qd", cfg.current]


def _required(rec: Recording, cfg: SignalConfig):
    for s in ("q", "qd", cfg.current):
        rec[s]  # raises one sentence naming the recording


def _motion(rec: Recording, cfg: SignalConfig) -> Motion:
    rate = rec.rate
    f = lambda x: smooth(x, rate, cfg.filter, cfg.cutoff, cfg.window, cfg.span)  # noqa: E731
    nv = rec.dof
    both = f(np.hstack([rec["q"], rec["qd"], rec[cfg.current]]))  # one filter pass for all three
    q, qd, cur = both[:, :nv], both[:, nv:2 * nv], both[:, 2 * nv:]
    qdd = f(central_difference(qd, 1.0 / rate))
    m = Motion(rec.t, q, qd, qdd, cur, rate)
    keep = (rec.t >= rec.t[0] + cfg.trim) & (rec.t <= rec.t[-1] - cfg.trim)
    step = 1
    if cfg.decimate_to and cfg.filter == "butterworth":
        step = max(1, int(rate // (cfg.decimate_to * cfg.cutoff)))
    idx = np.flatnonzero(keep)[::step]
    if len(idx) < 20:
        raise PayloadIDError(f"{rec.meta.get('source', 'recording')}: only {len(idx)} samples remain after trimming "
                             f"{cfg.trim:g} s at each end.")
    out = m.select(idx)
    out.rate = rate / step
    return out


def prepare(rec: Recording, cfg: SignalConfig | None = None) -> Motion:
    """One run on a uniform clock, smoothed, differentiated, trimmed."""
    cfg = cfg or SignalConfig()
    _required(rec, cfg)
    return _motion(resample(rec, cfg.rate, signals=_needed(cfg)), cfg)


def prepare_pair(unloaded: Recording, loaded: Recording, cfg: SignalConfig | None = None):
    """Unloaded and loaded runs of one trajectory, aligned sample by sample.
    Returns (unloaded Motion, loaded Motion, alignment info)."""
    cfg = cfg or SignalConfig()
    _required(unloaded, cfg)
    _required(loaded, cfg)
    u, lo, info = align_pair(unloaded, loaded, cfg.rate, cfg.max_misalignment, _needed(cfg))
    return _motion(u, cfg), _motion(lo, cfg), info


def split_halves(unloaded: Recording, loaded: Recording, cfg: SignalConfig | None = None):
    """Align a pair, then cut it in two halves in time: ((U1, L1), (U2, L2)) as recordings,
    for calibrating on one half and identifying on the other."""
    cfg = cfg or SignalConfig()
    u, lo, _ = align_pair(unloaded, loaded, cfg.rate, cfg.max_misalignment)
    h = u.n_samples // 2
    cut = lambda r, s: Recording(r.t[s], {k: v[s] for k, v in r.signals.items()}, dict(r.meta), [])  # noqa: E731
    return (cut(u, slice(0, h)), cut(lo, slice(0, h))), (cut(u, slice(h, None)), cut(lo, slice(h, None)))


__all__ = ["Motion", "SignalConfig", "prepare", "prepare_pair", "split_halves", "trim"]
