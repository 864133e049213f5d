"""A trained network on the stream: the monitor's estimator when it is given a model.

A network was trained on windows of one trajectory (the reference it carries), so it can
only be asked about a stream that follows that trajectory: the robot's own task cycle, as
seed 2 weighs goods while it handles them. Each hop, the newest samples (enough for the
model's window at every phase of its prediction hop, live.cycle) become a recording and go
through the model's own `predict`, which aligns them to its reference and refuses motion
that is not on it. A model that takes the torque difference (physics_fno) gets the part of
its unloaded run that matches the samples.

The estimate is the model's mass and calibrated std; a network reports no centre of mass
and no excitation, so those are None. A model given a calibration (use_calibration,
`monitor --model M --calibration C`) reads the stream's currents on its training drive's
scale.
"""

from __future__ import annotations

from payloadid.errors import PayloadIDError
from payloadid.identification.design import as_spec
from payloadid.live.cycle import CycleEstimator, UnloadedCycle
from payloadid.live.estimator import Estimate, check_stream_rate
from payloadid.neural.estimator import NeuralEstimator
from payloadid.recording.record import Recording
from payloadid.recording.sources import STREAM_SIGNALS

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


class NetworkEstimator(CycleEstimator):
    """The model's predict on the newest window_s of samples, every hop_s."""

    def __init__(self, robot, model: NeuralEstimator, hop_s: float, rate: float, unloaded: Recording | None = None,
                 window_s: float = 0.0, name: str = "the model"):
        check_model(model, robot, name)
        ref_rate = float(model.reference_.rate)
        check_stream_rate(rate, ref_rate, f"{name} was trained at")
        win = model.window_
        need = (win.length + win.predict_hop) / ref_rate + 2 * EDGE_S
        super().__init__(robot, hop_s, rate, max(float(window_s), need))
        self.model = model
        self.unloaded = None
        self._own = unloaded is None  # the model's own unloaded run: a calibration does not rescale it
        if model.needs_unloaded:
            self.unloaded = UnloadedCycle(unloaded if unloaded is not None else model.unloaded_recording())

    def identify(self, part: Recording) -> Estimate:
        unloaded = self.unloaded.part(part) if self.unloaded is not None else None
        p = self.model.predict([part], unloaded=unloaded, unloaded_is_training=self._own)[0]
        return Estimate(float(part.t[-1]), float(p["mass_kg"]), float(p["mass_std_kg"]), float(p["mass_std_kg"]),
                        None, None, None, part.n_samples, None)
