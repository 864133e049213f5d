"""Network sources: a UR robot over RTDE (the ur_rtde client) and a plain TCP stream of
one sample a line. `open_source(uri)` reads rtde://HOST[:PORT], tcp://HOST:PORT and
replay:FILE[?speed=S].

The TCP line protocol (docs/LIVE.md): one JSON object a line,
  {"t": 12.344, "q": [...], "qd": [...], "current": [...], "payload": 1.2, "payload_cog": [x, y, z]}
(payload and payload_cog optional; rad, rad/s, A, kg, m), or CSV with the same order:
t, q x dof, qd x dof, current x dof[, payload]. A line that cannot be read is counted and
skipped; the stream goes on.
"""

from __future__ import annotations

import json
import socket
import time
from typing import Iterator
from urllib.parse import parse_qs, urlparse

import numpy as np
import rtde_receive

from payloadid.errors import PayloadIDError
from payloadid.recording.readers import read_recording
from payloadid.recording.sources import Block, RecordingSource, SourceError, SourceLost

CONNECT_TIMEOUT = 3.0  # s
STALL_TIMEOUT = 5.0  # s without a sample: the link is taken as lost


def parse_line(line: str, dof: int):
    """(t, q, qd, current, payload) from one JSON or CSV line; ValueError if it is not one."""
    line = line.strip()
    if line.startswith("{"):
        d = json.loads(line)
        vals = [np.asarray(d[k], float) for k in ("q", "qd", "current")]
        t = float(d["t"])
        payload = None
        if d.get("payload") is not None:
            payload = (float(d["payload"]), tuple(float(x) for x in d.get("payload_cog", (0.0, 0.0, 0.0))))
    else:
        f = [float(x) for x in line.replace(",", " ").split()]
        if len(f) not in (1 + 3 * dof, 2 + 3 * dof):
            raise ValueError(f"{len(f)} fields, expected {1 + 3 * dof} or {2 + 3 * dof}")
        t = f[0]
        vals = [np.asarray(f[1 + k * dof:1 + (k + 1) * dof]) for k in range(3)]
        payload = (f[-1], (0.0, 0.0, 0.0)) if len(f) == 2 + 3 * dof else None
    if any(v.shape != (dof,) for v in vals) or not np.isfinite(t) or not all(np.isfinite(v).all() for v in vals):
        raise ValueError("wrong number of joints or a value that is not a number")
    return t, vals[0], vals[1], vals[2], payload


class TcpSource:
    def __init__(self, host: str, port: int, dof: int):
        self.host, self.port, self.dof = host, port, dof
        self.name = f"tcp://{host}:{port}"
        self.sock = None

    def open(self) -> None:
        try:
            self.sock = socket.create_connection((self.host, self.port), timeout=CONNECT_TIMEOUT)
        except OSError as e:
            raise SourceLost(f"{self.name} does not answer ({e.strerror or e}).") from None
        self.sock.settimeout(STALL_TIMEOUT)

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    def blocks(self) -> Iterator[Block]:
        buf, bad, good = b"", 0, 0
        while True:
            try:
                chunk = self.sock.recv(65536)
            except socket.timeout:
                raise SourceLost(f"{self.name} sent nothing for {STALL_TIMEOUT:g} s.") from None
            except OSError as e:
                raise SourceLost(f"{self.name} broke off ({e.strerror or e}).") from None
            if not chunk:
                raise SourceLost(f"{self.name} closed the connection.")
            buf += chunk
            *lines, buf = buf.split(b"\n")
            rows = []
            for raw in lines:
                if not raw.strip():
                    continue
                try:
                    rows.append(parse_line(raw.decode("utf-8", "replace"), self.dof))
                except (ValueError, KeyError, TypeError, json.JSONDecodeError):
                    bad += 1
                    if bad > 50 and good == 0:
                        raise SourceError(f"{self.name}: the first {bad} lines are not samples of a {self.dof}-joint "
                                          "robot (see the line protocol in docs/LIVE.md).") from None
            if rows:
                good += len(rows)
                t = np.array([r[0] for r in rows])
                yield Block(t, np.array([r[1] for r in rows]), np.array([r[2] for r in rows]),
                            np.array([r[3] for r in rows]), rows[-1][4], skipped=bad)
                bad = 0


# RTDE output names for the signals a stream needs, and the configured payload.
RTDE_VARIABLES = ["timestamp", "actual_q", "actual_qd", "actual_current", "payload", "payload_cog"]


class RtdeSource:
    """A UR controller over RTDE with the ur_rtde client (RTDEReceiveInterface). The client
    keeps the newest state; we poll it faster than the stream's rate and take each new
    timestamp once (samples the poll misses show as gaps in the timestamps)."""

    def __init__(self, host: str, port: int = 30004, frequency: float = -1.0):
        self.host, self.port, self.frequency = host, port, frequency
        self.name = f"rtde://{host}" + ("" if port == 30004 else f":{port}")
        self.rtde = None

    def open(self) -> None:
        try:  # the client gives a connect timeout of its own; probe first so an unreachable host fails fast
            socket.create_connection((self.host, self.port), timeout=CONNECT_TIMEOUT).close()
        except OSError as e:
            raise SourceLost(f"{self.name} does not answer on port {self.port} ({e.strerror or e}).") from None
        try:
            if self.port != 30004:
                raise SourceError("the ur_rtde client connects to port 30004 only; serve RTDE there.")
            self.rtde = rtde_receive.RTDEReceiveInterface(self.host, self.frequency, RTDE_VARIABLES)
        except RuntimeError as e:
            raise SourceLost(f"{self.name}: the RTDE handshake failed ({e}).") from None

    def close(self) -> None:
        if self.rtde is not None:
            try:
                self.rtde.disconnect()
            except RuntimeError:
                pass
            self.rtde = None

    def blocks(self) -> Iterator[Block]:
        r, last, quiet = self.rtde, -np.inf, time.monotonic()
        while True:
            if not r.isConnected():
                raise SourceLost(f"{self.name} closed the connection.")
            ts = r.getTimestamp()
            if ts > last:
                q, qd, cur = r.getActualQ(), r.getActualQd(), r.getActualCurrent()
                payload = (r.getPayload(), tuple(r.getPayloadCog()))
                last, quiet = ts, time.monotonic()
                yield Block(np.array([ts]), np.array([q]), np.array([qd]), np.array([cur]), payload)
            elif time.monotonic() - quiet > STALL_TIMEOUT:
                raise SourceLost(f"{self.name} sent nothing for {STALL_TIMEOUT:g} s.")
            else:
                time.sleep(0.0005)


def open_source(uri: str, dof: int):
    """A Source from rtde://HOST[:PORT], tcp://HOST:PORT or replay:FILE[?speed=S]."""
    if uri.startswith("replay:"):
        rest = uri[len("replay:"):]
        path, _, query = rest.partition("?")
        opts = parse_qs(query)
        try:
            speed = float(opts.get("speed", ["0"])[0])
        except ValueError:
            raise PayloadIDError(f"source {uri!r}: speed must be a number (0: as fast as possible).") from None
        rec = read_recording(path)
        return RecordingSource(rec, speed=speed, block=1, name=uri)
    u = urlparse(uri)
    if u.scheme not in ("rtde", "tcp") or not u.hostname:
        raise PayloadIDError(f"source {uri!r} is not rtde://HOST[:PORT], tcp://HOST:PORT or replay:FILE.")
    try:
        port = u.port
    except ValueError:
        raise PayloadIDError(f"source {uri!r} has a port that is not a number.") from None
    if u.scheme == "tcp":
        if port is None:
            raise PayloadIDError(f"source {uri!r} needs a port: tcp://HOST:PORT.")
        return TcpSource(u.hostname, port, dof)
    return RtdeSource(u.hostname, port or 30004)
