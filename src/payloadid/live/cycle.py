"""Estimators on the newest samples of a robot that repeats one trajectory (its task cycle,
or an excitation run in a loop), against a run of that trajectory.

`CycleEstimator` keeps the newest samples in a ring buffer allocated once and, every hop of
the source's clock, hands the last window_s of them, as a recording, to `identify`. Two
kinds: TS on the window against the matching part of an unloaded run of the cycle
(`TsCycleEstimator`, here: `monitor --method ts`), and a trained network (live.network,
`monitor --model`). A window the method refuses (the robot is off the cycle, the window
does not excite the payload) gives no estimate; the reason is kept in `skipped`, and the
monitor reports it once per change of reason.
"""

from __future__ import annotations

import numpy as np

from payloadid.errors import PayloadIDError
from payloadid.identification.calibration import Calibration
from payloadid.identification.design import as_spec
from payloadid.identification.ts import TorqueSolution
from payloadid.live.estimator import Estimate, check_stream_rate
from payloadid.recording.record import Recording
from payloadid.recording.sources import Block, SourceError
from payloadid.signal.align import resample

MARGIN_S = 0.5  # s of the unloaded run kept on each side of the matching part (alignment, filter edges)
TS_WINDOW_S = 4.0  # s: TS's window at least (shorter ones excite too little; 6 s gives a third of the std)


class UnloadedCycle:
    """An unloaded run of the cycle, ready to be matched to window after window: its
    positions on a uniform clock and their running sum of squares are computed once."""

    def __init__(self, unloaded: Recording):
        self.run, self.rate = unloaded, unloaded.rate
        self._q = resample(unloaded, self.rate, signals=["q"])["q"]  # (N, nv)
        self._cum = np.concatenate([[0.0], np.cumsum((self._q**2).sum(1))])

    def part(self, window: Recording, margin_s: float = MARGIN_S) -> Recording:
        """The span of the run whose positions match `window` (a few seconds of the same
        trajectory) best, among the places where all of `window` lies inside it, with
        margin_s on each side (the pair preparation then aligns the two to a fraction of a
        sample)."""
        u, pq = self.run, resample(window, self.rate, signals=["q"])["q"]
        n = pq.shape[0]
        if n > self._q.shape[0]:
            raise PayloadIDError(f"{window.meta.get('source', 'the window')} is longer than the unloaded run it is "
                                 "to be compared with.")
        # mean squared difference at every lag where the window fits: |u|^2 - 2 u.p + |p|^2
        cross = sum(np.correlate(self._q[:, j], pq[:, j], mode="valid") for j in range(self._q.shape[1]))
        msd = self._cum[n:] - self._cum[:-n] - 2 * cross + (pq**2).sum()
        t0 = u.t[0] + int(np.argmin(msd)) / self.rate
        sel = (u.t >= t0 - margin_s) & (u.t <= t0 + (window.t[-1] - window.t[0]) + margin_s)
        return Recording(u.t[sel], {s: v[sel] for s, v in u.signals.items()}, dict(u.meta))


class CycleEstimator:
    """push(block) -> the estimates due, one every hop_s of the source's clock once the
    buffer spans window_s. Subclasses give identify(part) -> Estimate (or raise
    PayloadIDError: no estimate, the reason kept in `skipped`)."""

    delay_s = 0.0  # no causal filters: each window is prepared whole

    def __init__(self, robot, hop_s: float, rate: float, window_s: float):
        self.spec = as_spec(robot)
        self.hop_s, self.rate, self.window_s = float(hop_s), float(rate), float(window_s)
        if not 0 < self.hop_s <= self.window_s:
            raise PayloadIDError(f"the hop ({hop_s} s) must be positive and not longer than the window "
                                 f"({self.window_s:g} s).")
        self.nv = self.spec.dof
        cap = int(np.ceil(self.window_s * self.rate * 1.2)) + 16  # allocated once; a jittery clock fits
        self._buf = np.empty((cap, 1 + 3 * self.nv))
        self._head = 0
        self._count = 0
        self._due = None
        self.skipped: str | None = None  # why the last window gave no estimate

    def set_configured(self, configured) -> None:  # no prior to centre on it
        pass

    def reset_filters(self) -> None:
        pass

    def push(self, block: Block) -> list[Estimate]:
        if block.dof != self.nv:
            raise SourceError(f"the stream has {block.dof} joints; {self.spec.name} has {self.nv}.")
        n, cap, nv = len(block.t), self._buf.shape[0], self.nv
        step = max(1, int(self.hop_s * self.rate))
        out: list[Estimate] = []
        if self._due is None:
            self._due = float(block.t[0]) + self.hop_s
        for i in range(0, n, step):  # a burst: an estimate for each hop it spans
            s = slice(i, min(n, i + step))
            idx = (self._head + np.arange(s.stop - s.start)) % cap
            self._buf[idx, 0] = block.t[s]
            self._buf[idx, 1:1 + nv], self._buf[idx, 1 + nv:1 + 2 * nv] = block.q[s], block.qd[s]
            self._buf[idx, 1 + 2 * nv:] = block.current[s]
            self._head = (self._head + idx.size) % cap
            self._count = min(self._count + idx.size, cap)
            newest = float(block.t[s][-1])
            if newest >= self._due:
                e = self.estimate()
                if e is not None:
                    out.append(e)
                while self._due <= newest:
                    self._due += self.hop_s
        return out

    def window(self) -> Recording:
        """The buffer's samples within window_s of the newest, in time order."""
        cap, nv = self._buf.shape[0], self.nv
        rows = self._buf[(self._head - self._count + np.arange(self._count)) % cap]
        rows = rows[rows[:, 0] > rows[-1, 0] - self.window_s]
        return Recording(rows[:, 0].copy(), {"q": rows[:, 1:1 + nv], "qd": rows[:, 1 + nv:1 + 2 * nv],
                                            "current": rows[:, 1 + 2 * nv:]},
                         {"source": "the stream's newest samples", "robot": self.spec.name})

    def estimate(self) -> Estimate | None:
        if not self._count:
            return None
        part = self.window()
        if part.t[-1] - part.t[0] < self.window_s - 2.0 / self.rate:
            return None  # the first window must be full
        try:
            e = self.identify(part)
        except PayloadIDError as err:
            self.skipped = str(err)
            return None
        self.skipped = None
        return e

    def identify(self, part: Recording) -> Estimate:
        raise NotImplementedError


class TsCycleEstimator(CycleEstimator):
    """TS on the window against the part of `unloaded` (a run of the same cycle without
    payload, at the stream's rate) that matches it. The stated std is TS's (noise, model
    choice, the calibration's gains, the friction change between the runs); the window's
    noise part (statistical and model choice) is what two windows of one payload differ by."""

    def __init__(self, robot, unloaded: Recording, hop_s: float, rate: float, window_s: float = TS_WINDOW_S,
                 calibration: Calibration | None = None):
        super().__init__(robot, hop_s, rate, max(float(window_s), TS_WINDOW_S))
        if unloaded.dof != self.spec.dof:
            raise PayloadIDError(f"{unloaded.meta.get('source', 'the unloaded run')} has {unloaded.dof} joints; "
                                 f"{self.spec.name} has {self.spec.dof}.")
        check_stream_rate(self.rate, unloaded.rate, "the unloaded run was recorded at",
                          " (record it at the stream's rate)")
        if unloaded.t[-1] - unloaded.t[0] < self.window_s + 2 * MARGIN_S:
            raise PayloadIDError(f"{unloaded.meta.get('source', 'the unloaded run')} lasts "
                                 f"{unloaded.t[-1] - unloaded.t[0]:.1f} s, shorter than TS's window "
                                 f"({self.window_s:g} s) and its margins.")
        self.unloaded = UnloadedCycle(unloaded)
        # mass and COM from a few seconds: no inertia, no projection onto a rigid body (nothing
        # carried is an answer here: a mass near zero is reported, not refused)
        self.ts = TorqueSolution(self.spec, calibration=calibration, inertia="mass_com", physical=False,
                                 allow_empty=True)

    def identify(self, part: Recording) -> Estimate:
        ts = self.ts.fit(part, self.unloaded.part(part))
        p = ts.choice_.std_parts
        noise = float(np.hypot(p["statistical"], p["model"]))
        com = None if ts.com_ is None else [float(x) for x in ts.com_]
        com_std = None if ts.com_std_ is None else [float(x) for x in ts.com_std_]
        return Estimate(float(part.t[-1]), float(ts.mass_), float(ts.mass_std_), noise, com, com_std,
                        float(1.0 / ts.fit_.cond_full), part.n_samples, None)
