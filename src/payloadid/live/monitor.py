"""The monitor: a source read on its own thread into a bounded queue (the source is never
blocked: a full queue drops the sample and counts it), an estimator and a change detector
on the caller's thread, one record per estimate, reconnection with back-off.

Counts: samples received, dropped (queue full), missing (gaps in the source's clock:
samples the source never delivered), late (a timestamp not after the last), malformed
(lines or packets the source skipped), reconnects. Latency is from a sample's arrival to
the estimate it completed.

The estimator is the window's least squares on a baseline (live.estimator, method
"window"), TS on the window against an unloaded run of the robot's cycle (live.cycle,
method "ts"), or a trained network when the monitor is given a model (live.network). One
that refuses the recent samples (off the cycle, too little excitation) gives a
{"warning": why} record when the reason first appears (the same reason with other
figures is not repeated) and {"warning": null} when estimates resume.
"""

from __future__ import annotations

import queue
import re
import threading
import time
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np

from payloadid.identification.design import as_spec
from payloadid.live.detect import ChangeDetector, DetectorConfig
from payloadid.live.config import MonitorConfig
from payloadid.identification.calibration import Calibration
from payloadid.live.cycle import CycleEstimator, TsCycleEstimator
from payloadid.live.estimator import Baseline, OnlineEstimator
from payloadid.live.network import NetworkEstimator
from payloadid.neural.estimator import NeuralEstimator
from payloadid.recording.record import Recording
from payloadid.recording.sources import Block, SourceError, SourceLost


@dataclass
class Stats:
    samples: int = 0
    dropped: int = 0
    missing: int = 0
    late: int = 0
    malformed: int = 0
    reconnects: int = 0
    estimates: int = 0
    latency_ms: list = field(default_factory=list)
    events: list = field(default_factory=list)
    messages: list = field(default_factory=list)

    def summary(self) -> dict:
        lat = np.asarray(self.latency_ms)
        d = {k: v for k, v in asdict(self).items() if k not in ("latency_ms",)}
        d["latency_ms_p50"] = float(np.percentile(lat, 50)) if lat.size else None
        d["latency_ms_p99"] = float(np.percentile(lat, 99)) if lat.size else None
        return d


_END = object()


class Monitor:
    """run() until the source ends, retries are spent, or stop() is called; on_record gets
    each record (estimates, events, notices) as a dict, on_block each block of samples used.
    The estimator: method "window" with a baseline; method "ts" with unloaded (a run of the
    cycle without payload) and optionally a calibration; or a model (a trained network;
    unloaded: the unloaded run of its trajectory, for a model that takes the torque
    difference; default the one it was trained with)."""

    def __init__(self, source, robot, baseline: Baseline | None, cfg: MonitorConfig | None = None,
                 configured: tuple[float, tuple] | None = None, on_record: Callable[[dict], None] | None = None,
                 on_block: Callable[[Block], None] | None = None, model: NeuralEstimator | None = None,
                 unloaded: Recording | None = None, method: str = "window", calibration: Calibration | None = None):
        if model is None and method == "window" and baseline is None:
            raise ValueError("the window's least squares needs a baseline.")
        if model is None and method == "ts" and unloaded is None:
            raise ValueError("TS on the window needs an unloaded run of the cycle.")
        if method not in ("window", "ts"):
            raise ValueError(f"method must be window or ts, not {method!r}.")
        self.model, self.unloaded, self.method, self.calibration = model, unloaded, method, calibration
        self.source, self.baseline, self.cfg = source, baseline, cfg or MonitorConfig()
        self.robot = robot
        self.configured_override = configured
        self.on_record = on_record or (lambda r: None)
        self.on_block = on_block or (lambda b: None)
        self.stats = Stats()
        self._q: queue.Queue = queue.Queue(maxsize=self.cfg.queue_samples)
        self._stop = threading.Event()
        self._error: Exception | None = None
        self.estimator: OnlineEstimator | CycleEstimator | None = None
        self._skipped: str | None = None
        self.detector: ChangeDetector | None = None

    def stop(self) -> None:
        self._stop.set()

    # ---- reader thread ------------------------------------------------------------------
    def _put(self, item) -> None:
        if not getattr(self.source, "live", True):  # a file played as fast as possible waits for us
            self._q.put(item)
            return
        try:
            self._q.put_nowait(item)
        except queue.Full:
            if isinstance(item, Block):
                self.stats.dropped += len(item.t)
            else:  # notices and the end must get through
                self._q.put(item)

    def _reader(self) -> None:
        cfg, tries, wait = self.cfg, 0, self.cfg.backoff_s
        try:
            while not self._stop.is_set():
                try:
                    self.source.open()
                    if tries:
                        self._put({"notice": "reconnected", "source": self.source.name})
                    wait = cfg.backoff_s
                    for block in self.source.blocks():
                        self._put(block)
                        if self._stop.is_set():
                            break
                    break  # the source ended
                except SourceLost as e:
                    self.source.close()
                    if cfg.retries >= 0 and tries >= cfg.retries:
                        self._put({"notice": "gave up", "source": self.source.name, "why": str(e)})
                        break
                    tries += 1
                    self.stats.reconnects += 1
                    self._put({"notice": "disconnected", "source": self.source.name, "why": str(e),
                               "retry_in_s": wait})
                    self._stop.wait(wait)
                    wait = min(2 * wait, cfg.backoff_max_s)
        except Exception as e:  # a stream that cannot be used: handed to the caller's thread
            self._error = e
        finally:
            self.source.close()
            self._put(_END)

    # ---- estimator side -------------------------------------------------------------
    def _start_estimator(self, blocks: list[Block]) -> None:
        t = np.concatenate([b.t for b in blocks])
        dt = np.diff(t)
        dt = dt[dt > 0]
        if dt.size < 5:
            raise SourceError(f"{self.source.name}: too few samples to tell the stream's rate.")
        rate = float(1.0 / np.percentile(dt, 10))  # a low percentile: samples the source missed lengthen steps
        configured = self.configured_override or blocks[-1].payload
        rated = as_spec(self.robot).rated_payload
        min_change = self.cfg.min_change_kg if self.cfg.min_change_kg is not None else 0.02 * rated
        if self.model is not None:
            self.estimator = NetworkEstimator(self.robot, self.model, self.cfg.hop_s, rate, self.unloaded,
                                              self.cfg.window_s)
        elif self.method == "ts":
            self.estimator = TsCycleEstimator(self.robot, self.unloaded, self.cfg.hop_s, rate, self.cfg.window_s,
                                              self.calibration)
        else:
            self.estimator = OnlineEstimator(self.robot, self.baseline, self.cfg.window_s, self.cfg.hop_s, configured,
                                             rate=rate, friction_drift=self.cfg.friction_drift)
        self.detector = ChangeDetector(DetectorConfig(self.cfg.k, self.cfg.hold_s, min_change),
                                       None if configured is None else configured[0])
        self._rate = rate
        self._configured = configured

    def run(self) -> Stats:
        th = threading.Thread(target=self._reader, daemon=True)
        th.start()
        first: list[Block] = []
        last_t = -np.inf
        try:
            while True:
                item = self._q.get()
                if item is _END:
                    break
                if isinstance(item, dict):
                    self.stats.messages.append(item)
                    self.on_record(item)
                    continue
                self.stats.samples += len(item.t)
                self.stats.malformed += item.skipped
                if self.estimator is None:
                    first.append(item)
                    if sum(len(b.t) for b in first) >= 25:
                        self._start_estimator(first)
                        for b in first:
                            last_t = self._feed(b, last_t)
                        first = []
                    continue
                last_t = self._feed(item, last_t)
        except KeyboardInterrupt:
            pass
        finally:
            self._stop.set()
            th.join(timeout=2)
        if self._error is not None:
            raise self._error
        return self.stats

    def _feed(self, b: Block, last_t: float) -> float:
        est, s = self.estimator, self.stats
        ok = b.t > last_t if b.t.size == 1 else np.concatenate([[b.t[0] > last_t], np.diff(b.t) > 0])
        if not ok.all():
            s.late += int((~ok).sum())
            if not ok.any():
                return last_t
            b = Block(b.t[ok], b.q[ok], b.qd[ok], b.current[ok], b.payload, b.received, b.skipped)
        steps = np.diff(np.concatenate([[last_t if np.isfinite(last_t) else b.t[0]], b.t])) * self._rate
        # a step of 2 periods is one missing sample; 1.5 (a controller clock's long tick) is none
        s.missing += int(np.maximum(np.floor(steps + 0.25) - 1, 0).sum())
        self.on_block(b)
        starts = np.flatnonzero(steps > 3.0)  # the filters restart across a gap, inside a block too
        edges = [0, *starts[starts > 0], len(b.t)]
        for a, z in zip(edges[:-1], edges[1:]):
            part = b if (a, z) == (0, len(b.t)) else Block(b.t[a:z], b.q[a:z], b.qd[a:z], b.current[a:z],
                                                            b.payload, b.received)
            if steps[a] > 3.0:
                est.reset_filters()
            self._push(part)
        return float(b.t[-1])

    def _push(self, b: Block) -> None:
        est, s = self.estimator, self.stats
        if b.payload is not None and self.configured_override is None and b.payload != self._configured:
            self._configured = b.payload
            est.set_configured(b.payload)
        estimates = est.push(b)
        why = getattr(est, "skipped", None)
        kind = None if why is None else re.sub(r"\d+(\.\d+)?", "#", why)  # the same reason with other figures
        if kind != self._skipped:
            self._skipped = kind
            self.on_record({"t": float(b.t[-1]), "warning": why})
        for e in estimates:
            lat = (time.monotonic() - b.received) * 1e3
            s.latency_ms.append(lat)
            s.estimates += 1
            configured = None if self._configured is None else self._configured[0]
            events = self.detector.update(e, configured)
            s.events += events
            rec = {"t": e.t, "mass_kg": e.mass_kg, "mass_std_kg": e.mass_std_kg, "com_m": e.com_m,
                   "com_std_m": e.com_std_m, "configured_kg": configured, "excitation": e.excitation,
                   "event": events[0] if events else None, "latency_ms": lat}
            self.on_record(rec)
            for extra in events[1:]:
                self.on_record({"t": e.t, "event": extra})
