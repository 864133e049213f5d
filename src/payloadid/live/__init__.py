"""Live payload monitoring: sources over the network, the online estimator on a sliding
window (or a trained network on the newest samples), change detection, the monitor loop,
and loopback servers for trying it without a robot."""

from payloadid.live.config import MonitorConfig
from payloadid.live.detect import ChangeDetector, DetectorConfig
from payloadid.live.estimator import Baseline, Estimate, OnlineEstimator
from payloadid.live.monitor import Monitor, Stats
from payloadid.live.network import NetworkEstimator
from payloadid.live.servers import Faults, RtdeReplayServer, TcpReplayServer
from payloadid.live.sources import RtdeSource, TcpSource, open_source, parse_line

__all__ = [
    "Baseline", "ChangeDetector", "DetectorConfig", "Estimate", "Faults", "Monitor", "MonitorConfig",
    "NetworkEstimator", "OnlineEstimator", "RtdeReplayServer", "RtdeSource", "Stats", "TcpReplayServer", "TcpSource", "open_source",
    "parse_line",
]
