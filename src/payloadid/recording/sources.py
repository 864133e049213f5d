"""Streams of samples: the Source protocol beside the file readers.

A source yields Blocks (a few samples each) until it ends. It raises SourceLost when the
link breaks (the caller may reopen it) and SourceError for a stream that cannot be used
(wrong joints, missing signals): one sentence, no retry. RecordingSource plays a
Recording, at real speed or as fast as it can; the network sources are in payloadid.live.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Iterator, Protocol

import numpy as np

from payloadid.errors import PayloadIDError
from payloadid.recording.record import Recording

STREAM_SIGNALS = ("q", "qd", "current")  # what identification on a stream needs per joint


class SourceError(PayloadIDError):
    """A stream that cannot be used; the message names what is wrong."""


class SourceLost(Exception):
    """The link to the source broke; it may be reopened."""


@dataclass
class Block:
    t: np.ndarray  # (n,) s, the source's clock
    q: np.ndarray  # (n, dof) rad
    qd: np.ndarray  # (n, dof) rad/s
    current: np.ndarray  # (n, dof) A
    payload: tuple[float, tuple[float, float, float]] | None = None  # what the controller is set to (kg, COM m)
    received: float = field(default_factory=time.monotonic)  # when it reached us (monotonic s)
    skipped: int = 0  # lines or packets the source could not read and skipped before this block

    def __post_init__(self):
        n = len(self.t)
        for name in STREAM_SIGNALS:
            a = getattr(self, name)
            if a.ndim != 2 or a.shape[0] != n:
                raise SourceError(f"stream block: {name} has shape {a.shape}, expected ({n}, joints).")

    @property
    def dof(self) -> int:
        return self.q.shape[1]


class Source(Protocol):
    name: str

    def open(self) -> None: ...

    def blocks(self) -> Iterator[Block]: ...

    def close(self) -> None: ...


class RecordingSource:
    """Plays a Recording in blocks of `block` samples: at `speed` x real time (1: as
    recorded), or as fast as possible (speed 0). The configured payload is the
    recording's `configured_payload` meta (kg, COM) when it has one."""

    def __init__(self, rec: Recording, speed: float = 0.0, block: int = 1, name: str | None = None):
        missing = [s for s in STREAM_SIGNALS if s not in rec.signals]
        if missing:
            raise SourceError(f"{rec.meta.get('source', 'the recording')} has no {', '.join(missing)} signal; "
                              f"a stream needs {', '.join(STREAM_SIGNALS)}.")
        if speed < 0 or block < 1:
            raise SourceError("replay speed must not be negative and the block at least one sample.")
        self.rec, self.speed, self.block = rec, speed, block
        self.live = speed > 0  # played at a pace: a slow reader loses samples, as from a robot
        self.name = name or f"replay:{rec.meta.get('source', 'recording')}"
        cfg = rec.meta.get("configured_payload")
        self.payload = None if cfg is None else (float(cfg["mass_kg"]), tuple(cfg.get("com_m", (0.0, 0.0, 0.0))))

    def open(self) -> None:
        pass

    def close(self) -> None:
        pass

    def blocks(self) -> Iterator[Block]:
        r, t = self.rec, self.rec.t
        start = time.monotonic()
        for i in range(0, r.n_samples, self.block):
            s = slice(i, i + self.block)
            if self.speed > 0:
                wait = start + (t[s][-1] - t[0]) / self.speed - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
            yield Block(t[s], r["q"][s], r["qd"][s], r["current"][s], self.payload)
