"""The digital twin: MuJoCo forward dynamics of a perturbed robot with drives, friction and sensors."""

from payloadid.sim.config import TwinConfig
from payloadid.sim.protocols import PROTOCOLS, Protocol, load_config, protocol_runs, read_twin, simulate, simulate_replay
from payloadid.sim.replay import SplineTrajectory, trajectory_from
from payloadid.sim.scenarios import Scenario, flange_acceleration, scale_to_peak_acceleration
from payloadid.sim.twin import Twin, WithRest, payload_link, perturbed_spec

__all__ = [
    "PROTOCOLS", "Protocol", "Scenario", "Twin", "TwinConfig", "WithRest", "flange_acceleration", "load_config", "payload_link",
    "perturbed_spec", "protocol_runs", "read_twin", "simulate_replay", "SplineTrajectory", "trajectory_from", "scale_to_peak_acceleration", "simulate",
]
