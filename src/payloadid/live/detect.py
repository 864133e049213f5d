"""Change detection on the estimate stream: pick and drop events, and a mismatch with the
payload the controller was told.

The estimate departs from the current level when they differ by more than k standard
deviations of the window's noise (both combined; the baseline's and the gains' errors are
shared by consecutive windows, so they hardly move a difference) and by at least
min_change_kg. The level's std also holds the spread of the recent estimates at it: the
gains' errors project differently on different motions, so windows of one payload differ
by more than their noise where the gains are not calibrated. The configured payload is compared with the level's full std. A departure
sustained for hold_s becomes an event once the estimate has settled (it agrees with the one
before: a window that straddles the change still moves from hop to hop), so the event's
mass comes from windows that hold only samples after the change. Noise does not alarm: it
would have to stay k std away for the whole hold. An estimate whose noise std is more than
UNINFORMATIVE times the level's does not move the level (a window that straddles a change
fits badly and says so with a wide std: it lies within the band only because the band is
wide, and following it would walk the level across the change without an event).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from payloadid.errors import PayloadIDError
from payloadid.live.estimator import Estimate


HOLD_SLACK_S = 0.1  # estimates fall on the rows' times (every few samples), not on exact hops
UNINFORMATIVE = 3.0  # an estimate whose noise std is this many times the level's does not move the level


@dataclass
class DetectorConfig:
    k: float = 3.0  # standard deviations
    hold_s: float = 2.0  # s a departure must last
    min_change_kg: float = 0.1  # smaller changes are not events

    def __post_init__(self):
        if not self.k > 0 or self.hold_s < 0 or self.min_change_kg < 0:
            raise PayloadIDError("detector: k must be positive, hold_s and min_change_kg not negative.")


class ChangeDetector:
    def __init__(self, cfg: DetectorConfig | None = None, configured_kg: float | None = None):
        self.cfg = cfg or DetectorConfig()
        self.configured_kg = configured_kg
        self.level: tuple[float, float] | None = None  # (mass, std) of the payload held now
        self._since: float | None = None  # when the current departure began
        self.mismatch = False
        self._prev: tuple[float, float] | None = None
        self._hist: deque = deque(maxlen=20)  # estimates at the current level

    def _differs(self, m: float, s: float, ref: float, ref_std: float) -> bool:
        return abs(m - ref) > max(self.cfg.k * np.hypot(s, ref_std), self.cfg.min_change_kg)

    def update(self, e: Estimate, configured_kg: float | None = None) -> list[dict]:
        if configured_kg is not None:
            self.configured_kg = configured_kg
        events: list[dict] = []
        m, s = e.mass_kg, e.mass_noise_std_kg
        if not np.isfinite(m) or not np.isfinite(s):
            return events
        if self.level is None:
            self.level = (m, s)
            self._full = e.mass_std_kg
        spread = float(np.std(self._hist)) if len(self._hist) >= 4 else 0.0
        if self._differs(m, s, self.level[0], float(np.hypot(self.level[1], spread))):
            if self._since is None:
                self._since = e.t
            settled = self._prev is not None and not self._differs(m, s, *self._prev)
            if e.t - self._since >= self.cfg.hold_s - HOLD_SLACK_S and settled:
                kind = "pick" if m > self.level[0] else "drop"
                events.append({"type": kind, "t": e.t, "since": self._since, "from_kg": self.level[0],
                               "mass_kg": m, "mass_std_kg": e.mass_std_kg})
                self.level, self._since, self._full = (m, s), None, e.mass_std_kg
                self._hist.clear()
        else:
            self._since = None
            if s <= UNINFORMATIVE * self.level[1]:
                self._hist.append(m)
                self.level, self._full = (m, s), e.mass_std_kg  # follows the estimate while it stays within the band
            # else: an estimate far less certain than the level (a window that straddles a change
            # and fits badly) is within the band because it is wide: it does not move the level
        self._prev = (m, s)
        if self.configured_kg is not None and self._since is None:
            bad = self._differs(self.level[0], self._full, self.configured_kg, 0.0)
            if bad != self.mismatch:
                self.mismatch = bad
                events.append({"type": "mismatch" if bad else "match", "t": e.t, "mass_kg": self.level[0],
                               "mass_std_kg": self._full, "configured_kg": self.configured_kg})
        return events
