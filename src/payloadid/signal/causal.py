"""Causal filters for streams: each call takes the next block of samples and keeps its state,
so a stream cut into blocks of any size gives the same output as the whole signal at once.

The offline filters (signal.filters) are zero-phase over whole runs; these delay. Every
signal the identification uses passes through the same low-pass, so all carry the same
delay and the rigid-body equation still holds between them.
"""

from __future__ import annotations

import numpy as np
import scipy.signal

from payloadid.errors import PayloadIDError


class CausalLowpass:
    """Butterworth low-pass, state per channel. Blocks are (n, channels). Each second-order
    section runs as its own lfilter (a few times cheaper than sosfilt on short blocks)."""

    def __init__(self, rate: float, cutoff: float = 10.0, order: int = 2, channels: int = 1):
        if not 0 < cutoff < rate / 2:
            raise PayloadIDError(f"low-pass cut-off {cutoff:g} Hz must lie between 0 and half the sample rate "
                                 f"({rate / 2:g} Hz).")
        self.rate, self.cutoff, self.order, self.channels = float(rate), float(cutoff), order, channels
        self.sos = scipy.signal.butter(order, cutoff, fs=rate, output="sos")
        self._sections = [(sec[:3], sec[3:]) for sec in self.sos]
        dc = [float(np.sum(b) / np.sum(a)) for b, a in self._sections]
        # steady state of each section for a unit input to the whole cascade
        self._zi_unit = [scipy.signal.lfilter_zi(b, a) * float(np.prod(dc[:k]))
                         for k, (b, a) in enumerate(self._sections)]
        self.zi = None  # per section (2, channels) once the first sample is seen

    @property
    def delay_s(self) -> float:
        w, gd = scipy.signal.group_delay(scipy.signal.sos2tf(self.sos), w=[1e-4], fs=self.rate)
        return float(gd[0]) / self.rate

    def __call__(self, x) -> np.ndarray:
        x = np.asarray(x, float)
        if x.ndim != 2 or x.shape[1] != self.channels:
            raise PayloadIDError(f"causal filter: expected blocks (n, {self.channels}), got {x.shape}.")
        if x.shape[0] == 0:
            return x.copy()
        if self.zi is None:  # start at rest on the first value: no step transient
            self.zi = [z[:, None] * x[0][None, :] for z in self._zi_unit]
        y = x
        for k, (b, a) in enumerate(self._sections):
            y, self.zi[k] = scipy.signal.lfilter(b, a, y, axis=0, zi=self.zi[k])
        return y


class CausalDerivative:
    """Central difference of a stream, one sample late: for each new sample i (from the
    third on) the derivative at sample i-1, (x[i] - x[i-2]) / (2 dt). Blocks are (n, channels)."""

    def __init__(self, dt: float, channels: int):
        if not dt > 0:
            raise PayloadIDError(f"causal derivative: the sample period must be positive, got {dt}.")
        self.dt, self.channels = float(dt), channels
        self._tail = np.empty((0, channels))  # up to the last two samples seen

    def __call__(self, x) -> np.ndarray:
        x = np.concatenate([self._tail, np.asarray(x, float)])
        self._tail = x[-2:]
        return (x[2:] - x[:-2]) / (2 * self.dt)


class CausalStates:
    """The streaming counterpart of signal.prepare for one run: q, qd and current through
    the same low-pass; qdd by a causal central difference of the filtered qd. Rows come
    out one sample late, all aligned; the filters' common delay is `delay_s`."""

    def __init__(self, rate: float, dof: int, cutoff: float = 10.0, order: int = 2):
        self.dof = dof
        self.lowpass = CausalLowpass(rate, cutoff, order, channels=3 * dof)
        self.deriv = CausalDerivative(1.0 / rate, dof)
        self._last = None  # the newest filtered row and time, held back one sample

    @property
    def delay_s(self) -> float:
        return self.lowpass.delay_s

    def __call__(self, t, q, qd, current):
        """Blocks (n,), (n, dof) x 3 -> t, q, qd, qdd, current of the rows now complete."""
        n = self.dof
        f = self.lowpass(np.concatenate([q, qd, current], axis=1))  # (n, 3 dof)
        qdd = self.deriv(f[:, n:2 * n])
        rows = np.concatenate([self._last[1], f]) if self._last is not None else f
        times = np.concatenate([self._last[0], t]) if self._last is not None else np.asarray(t, float)
        self._last = (times[-1:], rows[-1:])
        m = qdd.shape[0]  # complete rows: the ones before the newest
        rows, times = rows[-m - 1:-1], times[-m - 1:-1]
        return times, rows[:, :n], rows[:, n:2 * n], qdd, rows[:, 2 * n:]
