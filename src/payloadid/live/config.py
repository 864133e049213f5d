"""The monitor's settings (no heavy imports: the CLI takes its defaults from here)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from payloadid.errors import PayloadIDError

MAX_WINDOW_S = 600.0  # a longer window is no live estimate, and its buffers would not fit in memory


@dataclass
class MonitorConfig:
    window_s: float = 2.0  # s of samples per estimate
    hop_s: float = 0.5  # s between estimates
    k: float = 3.0  # a change is k std beyond the current level ...
    hold_s: float = 2.0  # ... sustained this long (at least the window: the new mass is clean)
    min_change_kg: float | None = None  # smaller changes are not events; None: 2 % of the rated payload
    friction_drift: float = 0.3  # prior std of each joint's friction change, a fraction of the baseline's; 0: none
    queue_samples: int = 20000  # samples the reader may be ahead of the estimator
    retries: int = -1  # reconnections before giving up; -1: for ever
    backoff_s: float = 0.5  # first wait before a reconnection, doubled each time ...
    backoff_max_s: float = 10.0  # ... up to this

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if v is not None and not math.isfinite(v):
                raise PayloadIDError(f"monitor {f.name} must be a finite number, got {v}.")
        if self.window_s > MAX_WINDOW_S:
            raise PayloadIDError(f"monitor window_s must be at most {MAX_WINDOW_S:g} s, got {self.window_s:g} s.")
        for name in ("window_s", "hop_s", "k", "backoff_s", "backoff_max_s"):
            if not getattr(self, name) > 0:
                raise PayloadIDError(f"monitor {name} must be positive, got {getattr(self, name)}.")
        if self.hop_s > self.window_s:
            raise PayloadIDError(f"monitor hop_s ({self.hop_s}) must not exceed window_s ({self.window_s}).")
        if self.hold_s < 0 or (self.min_change_kg is not None and self.min_change_kg < 0):
            raise PayloadIDError("monitor hold_s and min_change_kg must not be negative.")
        if self.friction_drift < 0:
            raise PayloadIDError(f"monitor friction_drift must not be negative, got {self.friction_drift}.")
        if self.queue_samples < 1 or self.retries < -1:
            raise PayloadIDError("monitor queue_samples must be at least 1 and retries at least -1.")
