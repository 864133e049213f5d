"""The digital twin: MuJoCo forward dynamics of a perturbed robot with drives, friction and sensors."""

from payloadid.sim.config import TwinConfig
from payloadid.sim.protocols import PROTOCOLS, Protocol, load_config, protocol_runs, simulate
from payloadid.sim.twin import Twin, payload_link, perturbed_spec

__all__ = ["PROTOCOLS", "Protocol", "load_config", "protocol_runs", "simulate", "Twin", "TwinConfig", "payload_link", "perturbed_spec"]
