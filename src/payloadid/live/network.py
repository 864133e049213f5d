"""A trained network on the stream: the monitor's estimator when it is given a model.

A network was trained on windows of one trajectory (the reference it carries), so it can
only be asked about a stream that follows that trajectory: the robot's own task cycle, as
seed 2 weighs goods while it handles them. Each hop, the newest samples (enough for the
model's window at every phase of its prediction hop) become a recording and go through the
model's own `predict`, which aligns them to its reference and refuses motion that is not
on it. A model that takes the torque difference (physics_fno) gets the part of its
unloaded run that matches the samples (found by the same alignment as a classical pair).

The estimate is the model's mass and calibrated std; a network reports no centre of mass
and no excitation, so those are None. Windows the model refuses give no estimate, and the
reason is kept in `skipped` (the monitor reports it once per change of reason).
"""

from __future__ import annotations

import numpy as np

from payloadid.errors import PayloadIDError
from payloadid.identification.design import as_spec
from payloadid.live.estimator import Estimate
from payloadid.neural.estimator import NeuralEstimator
from payloadid.recording.record import Recording
from payloadid.recording.sources import STREAM_SIGNALS, Block, SourceError
from payloadid.signal.align import resample

MARGIN_S = 0.5  # s of the unloaded run kept on each side of the matching part (alignment, filter edges)
EDGE_S = 1.0  # s on each side beyond the model's window (filter edges and near-rests the pair preparation drops)


def check_model(model: NeuralEstimator, robot, path: str = "the model") -> None:
    """One sentence when the model cannot run on this robot's stream."""
    spec = as_spec(robot)
    if model.robot_ != spec.name:
        raise PayloadIDError(f"{path} was trained on robot {model.robot_!r}, not {spec.name!r}.")
    miss = [s for s in model.input_signals if s not in STREAM_SIGNALS]
    if miss:
        raise PayloadIDError(f"{path} was trained on signal(s) {', '.join(miss)} as well, which a stream does not "
                             f"carry ({', '.join(STREAM_SIGNALS)}); train it with --signals 3.")


def matching_part(unloaded: Recording, part: Recording, margin_s: float = MARGIN_S) -> Recording:
    """The span of `unloaded` whose positions match `part` (a few seconds of the same
    trajectory) best, among the places where all of `part` lies inside it, with margin_s on
    each side (the pair preparation then aligns the two to a fraction of a sample)."""
    rate = unloaded.rate
    uq, pq = resample(unloaded, rate, signals=["q"])["q"], resample(part, rate, signals=["q"])["q"]
    n = pq.shape[0]
    if n > uq.shape[0]:
        raise PayloadIDError(f"{part.meta.get('source', 'the window')} is longer than the unloaded run it is to be "
                             "compared with.")
    # mean squared difference at every lag where the part fits: |u|^2 - 2 u.p + |p|^2
    cu = np.concatenate([[0.0], np.cumsum((uq**2).sum(1))])
    cross = sum(np.correlate(uq[:, j], pq[:, j], mode="valid") for j in range(uq.shape[1]))
    msd = cu[n:] - cu[:-n] - 2 * cross + (pq**2).sum()
    t0 = unloaded.t[0] + int(np.argmin(msd)) / rate
    sel = (unloaded.t >= t0 - margin_s) & (unloaded.t <= t0 + (part.t[-1] - part.t[0]) + margin_s)
    return Recording(unloaded.t[sel], {s: v[sel] for s, v in unloaded.signals.items()}, dict(unloaded.meta))


class NetworkEstimator:
    """push(block) -> the estimates due, one every hop_s of the source's clock once the
    buffer spans the model's window."""

    def __init__(self, robot, model: NeuralEstimator, hop_s: float, rate: float, unloaded: Recording | None = None,
                 window_s: float = 0.0, name: str = "the model"):
        self.spec = as_spec(robot)
        check_model(model, self.spec, name)
        self.model, self.hop_s, self.rate = model, float(hop_s), float(rate)
        ref_rate = float(model.reference_.rate)
        if abs(self.rate / ref_rate - 1) > 0.1:
            raise SourceError(f"the stream runs at {self.rate:.4g} Hz; {name} was trained at {ref_rate:.4g} Hz.")
        win = model.window_
        self.window_s = max(float(window_s), (win.length + win.predict_hop) / ref_rate + 2 * EDGE_S)
        self.unloaded = unloaded
        if model.needs_unloaded and unloaded is None:
            self.unloaded = model.unloaded_recording()
        self.nv = self.spec.dof
        cap = int(np.ceil(self.window_s * self.rate * 1.2)) + 16  # allocated once; a jittery clock fits
        self._buf = np.empty((cap, 1 + 3 * self.nv))
        self._head = 0
        self._count = 0
        self._due = None
        self.skipped: str | None = None  # why the last window gave no estimate
        self.delay_s = 0.0

    def set_configured(self, configured) -> None:  # the network has no prior to centre
        pass

    def reset_filters(self) -> None:  # no causal filters: each window is prepared whole
        pass

    def push(self, block: Block) -> list[Estimate]:
        if block.dof != self.nv:
            raise SourceError(f"the stream has {block.dof} joints; {self.spec.name} has {self.nv}.")
        n, cap, nv = len(block.t), self._buf.shape[0], self.nv
        out: list[Estimate] = []
        if self._due is None:
            self._due = float(block.t[0]) + self.hop_s
        for i in range(0, n, max(1, int(self.hop_s * self.rate))):  # a burst: an estimate for each hop it spans
            s = slice(i, min(n, i + max(1, int(self.hop_s * self.rate))))
            m = s.stop - s.start
            idx = (self._head + np.arange(m)) % cap
            self._buf[idx, 0] = block.t[s]
            self._buf[idx, 1:1 + nv], self._buf[idx, 1 + nv:1 + 2 * nv] = block.q[s], block.qd[s]
            self._buf[idx, 1 + 2 * nv:] = block.current[s]
            self._head = (self._head + m) % cap
            self._count = min(self._count + m, cap)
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
            unloaded = matching_part(self.unloaded, part) if self.model.needs_unloaded else None
            p = self.model.predict([part], unloaded=unloaded)[0]
        except PayloadIDError as e:
            self.skipped = str(e)
            return None
        self.skipped = None
        return Estimate(float(part.t[-1]), float(p["mass_kg"]), float(p["mass_std_kg"]), float(p["mass_std_kg"]),
                        None, None, None, part.n_samples, None)
