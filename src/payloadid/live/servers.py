"""Loopback servers that play a recording to a monitor as a robot would: a plain TCP line
stream and enough of UR's RTDE protocol for the real ur_rtde client (protocol version,
controller version, output setup, start, pause, data packages). Both bind 127.0.0.1
unless told otherwise, pace the samples by the recording's clock (x speed) and can inject
faults: a dropped connection, a malformed line or packet, a stall, a burst.

While no client is connected the recording goes on, so the samples of that time are lost,
as they would be from a robot.
"""

from __future__ import annotations

import json
import select
import socket
import struct
import threading
import time
from dataclasses import dataclass

import numpy as np

from payloadid.errors import PayloadIDError
from payloadid.recording.record import Recording


@dataclass(frozen=True)
class Faults:
    drop_at: int | None = None  # close the connection after this sample
    malformed_at: tuple[int, ...] = ()  # send something unreadable instead of these samples
    stall_at: int | None = None  # stop sending for stall_s before this sample (then catch up at once)
    stall_s: float = 0.0
    burst_at: int | None = None  # send `burst` samples at once from this one, ahead of their time
    burst: int = 0


class ReplayServer:
    """Base: accept a client, stream the recording's samples in order, paced; subclasses frame them."""

    def __init__(self, rec: Recording, host: str = "127.0.0.1", port: int = 0, speed: float = 1.0,
                 faults: Faults | None = None, loop: bool = False):
        if not speed > 0:
            raise PayloadIDError("replay speed must be positive.")
        self.rec, self.speed, self.faults, self.loop = rec, speed, faults or Faults(), loop
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.sock.bind((host, port))
        except OSError as e:
            self.sock.close()
            raise PayloadIDError(f"cannot listen on {host}:{port} ({e.strerror or e}).") from None
        self.sock.listen(4)
        self.host, self.port = self.sock.getsockname()[:2]
        self.sent = 0  # samples sent, over all connections
        self.connections = 0
        self.done = threading.Event()
        self._stop = threading.Event()
        self._thread = None
        self._pos = 0
        self._start = None

    # ---- control --------------------------------------------------------------------
    def start(self) -> "ReplayServer":
        self._thread = threading.Thread(target=self.serve, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        try:
            self.sock.close()
        except OSError:
            pass
        if self._thread is not None:
            self._thread.join(timeout=5)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    # ---- pacing ---------------------------------------------------------------------
    def _due(self, i: int) -> float:
        t = self.rec.t
        return self._start + (t[i] - t[0]) / self.speed

    def _now_index(self) -> int:
        """The sample due now (what a robot would be at)."""
        el = (time.monotonic() - self._start) * self.speed + self.rec.t[0]
        return int(min(np.searchsorted(self.rec.t, el), self.rec.n_samples))

    def serve(self) -> None:
        self.sock.settimeout(0.2)
        while not self._stop.is_set():
            try:
                conn, _ = self.sock.accept()
            except socket.timeout:
                continue
            except OSError:
                break
            self.connections += 1
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            try:
                if self.handshake(conn):
                    if self._start is None:
                        self._start = time.monotonic()
                    else:
                        self._pos = max(self._pos, self._now_index())  # what came while nobody listened is lost
                    self._stream(conn)
            except (OSError, ConnectionError):
                pass
            finally:
                conn.close()
            if self._pos >= self.rec.n_samples:
                if not self.loop:  # the recording is over: nobody can connect any more
                    self.sock.close()
                    self.done.set()
                    break
                self._pos, self._start = 0, time.monotonic()

    def _stream(self, conn) -> None:
        f, n = self.faults, self.rec.n_samples
        while self._pos < n and not self._stop.is_set():
            i = self._pos
            if f.stall_at == i and f.stall_s > 0:
                time.sleep(f.stall_s)
            burst = f.burst_at is not None and f.burst_at <= i < f.burst_at + f.burst
            if not burst:
                wait = self._due(i) - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
            if not self.poll_client(conn):
                return
            conn.sendall(self.malformed(i) if i in f.malformed_at else self.frame(i))
            self._pos = i + 1
            self.sent += 1
            if f.drop_at == i:
                self.faults = Faults(**{**f.__dict__, "drop_at": None})  # once
                return

    # ---- framing (subclasses) -------------------------------------------------------------
    def handshake(self, conn) -> bool:
        return True

    def poll_client(self, conn) -> bool:
        """False when the client has gone (or asked to stop)."""
        r, _, _ = select.select([conn], [], [], 0)
        if r:
            try:
                if not conn.recv(4096, socket.MSG_PEEK):
                    return False
            except OSError:
                return False
            return self.client_message(conn)
        return True

    def client_message(self, conn) -> bool:
        conn.recv(4096)
        return True

    def frame(self, i: int) -> bytes:
        raise NotImplementedError

    def malformed(self, i: int) -> bytes:
        raise NotImplementedError


def _configured(rec: Recording):
    cfg = rec.meta.get("configured_payload")
    return (0.0, [0.0, 0.0, 0.0]) if cfg is None else (float(cfg["mass_kg"]), list(cfg.get("com_m", [0, 0, 0])))


class TcpReplayServer(ReplayServer):
    """One JSON object a line (the protocol of live.sources.TcpSource)."""

    def __init__(self, rec: Recording, *args, **kw):
        super().__init__(rec, *args, **kw)
        m, c = _configured(rec)
        t0 = rec.t[0]
        q, qd, cur = rec["q"], rec["qd"], rec["current"]
        self._lines = [(json.dumps({"t": round(float(rec.t[i] - t0), 6), "q": q[i].tolist(), "qd": qd[i].tolist(),
                                    "current": cur[i].tolist(), "payload": m, "payload_cog": c}) + "\n").encode()
                       for i in range(rec.n_samples)]

    def frame(self, i: int) -> bytes:
        return self._lines[i]

    def malformed(self, i: int) -> bytes:
        return b'{"t": 1.0, "q": [0.1, oops\n'


# ---- RTDE ---------------------------------------------------------------------------------
RTDE_REQUEST_PROTOCOL_VERSION = 86  # 'V'
RTDE_GET_URCONTROL_VERSION = 118  # 'v'
RTDE_TEXT_MESSAGE = 77  # 'M'
RTDE_DATA_PACKAGE = 85  # 'U'
RTDE_CONTROL_PACKAGE_SETUP_OUTPUTS = 79  # 'O'
RTDE_CONTROL_PACKAGE_SETUP_INPUTS = 73  # 'I'
RTDE_CONTROL_PACKAGE_START = 83  # 'S'
RTDE_CONTROL_PACKAGE_PAUSE = 80  # 'P'

# output name -> (type, what it is in a recording)
RTDE_OUTPUTS = {
    "timestamp": ("DOUBLE", "t"),
    "actual_q": ("VECTOR6D", "q"),
    "actual_qd": ("VECTOR6D", "qd"),
    "actual_current": ("VECTOR6D", "current"),
    "joint_control_output": ("VECTOR6D", "control_current"),
    "target_q": ("VECTOR6D", "q_target"),
    "target_qd": ("VECTOR6D", "qd_target"),
    "target_qdd": ("VECTOR6D", "qdd_target"),
    "target_current": ("VECTOR6D", "current_target"),
    "target_moment": ("VECTOR6D", "torque_target"),
    "payload": ("DOUBLE", "payload"),
    "payload_cog": ("VECTOR3D", "payload_cog"),
}


def rtde_packet(kind: int, body: bytes = b"") -> bytes:
    return struct.pack(">HB", 3 + len(body), kind) + body


def _recv_exact(conn, n: int) -> bytes:
    out = b""
    while len(out) < n:
        chunk = conn.recv(n - len(out))
        if not chunk:
            raise ConnectionError("client closed")
        out += chunk
    return out


def read_packet(conn) -> tuple[int, bytes]:
    size, kind = struct.unpack(">HB", _recv_exact(conn, 3))
    return kind, _recv_exact(conn, size - 3) if size > 3 else b""


class RtdeReplayServer(ReplayServer):
    """UR's RTDE (protocol 2) from a recording: a CB3 controller (3.15) for recordings at
    125 Hz, an e-Series one (5.11) otherwise. Served outputs: RTDE_OUTPUTS; a name outside
    them is answered NOT_FOUND, as a controller does. Inputs are not served."""

    def __init__(self, rec: Recording, host: str = "127.0.0.1", port: int = 30004, **kw):
        if rec.dof != 6:
            raise PayloadIDError(f"RTDE serves 6-joint UR robots; the recording has {rec.dof} joints.")
        super().__init__(rec, host, port, **kw)
        self.version = (3, 15, 7, 0) if rec.rate < 250 else (5, 11, 0, 0)
        self.recipe: list[str] = []
        m, c = _configured(rec)
        self._cols = {"t": (rec.t - rec.t[0])[:, None], "payload": np.full((rec.n_samples, 1), m),
                      "payload_cog": np.tile(np.asarray(c, float), (rec.n_samples, 1))}
        self._cols.update({k: v for k, v in rec.signals.items()})
        self._packed = None

    def handshake(self, conn) -> bool:
        self.recipe = []
        while True:
            r, _, _ = select.select([conn], [], [], 10.0)
            if not r:
                return False
            kind, body = read_packet(conn)
            if kind == RTDE_REQUEST_PROTOCOL_VERSION:
                (ver,) = struct.unpack(">H", body[:2])
                conn.sendall(rtde_packet(kind, struct.pack(">B", 1 if ver in (1, 2) else 0)))
            elif kind == RTDE_GET_URCONTROL_VERSION:
                conn.sendall(rtde_packet(kind, struct.pack(">IIII", *self.version)))
            elif kind == RTDE_CONTROL_PACKAGE_SETUP_OUTPUTS:
                names = [n for n in body[8:].decode().split(",") if n]
                types = [RTDE_OUTPUTS[n][0] if n in RTDE_OUTPUTS and RTDE_OUTPUTS[n][1] in self._cols else "NOT_FOUND"
                         for n in names]
                self.recipe = names
                ok = "NOT_FOUND" not in types
                conn.sendall(rtde_packet(kind, struct.pack(">B", 1 if ok else 0) + ",".join(types).encode()))
                if ok:
                    self._pack()
            elif kind == RTDE_CONTROL_PACKAGE_SETUP_INPUTS:
                names = [n for n in body.decode().split(",") if n]
                conn.sendall(rtde_packet(kind, struct.pack(">B", 0) + ",".join(["NOT_FOUND"] * len(names)).encode()))
            elif kind == RTDE_CONTROL_PACKAGE_START:
                ok = bool(self.recipe)
                conn.sendall(rtde_packet(kind, struct.pack(">B", int(ok))))
                if ok:
                    return True
            elif kind == RTDE_CONTROL_PACKAGE_PAUSE:
                conn.sendall(rtde_packet(kind, struct.pack(">B", 1)))
            else:
                conn.sendall(rtde_packet(RTDE_TEXT_MESSAGE, self._text(f"unsupported package {kind}")))

    @staticmethod
    def _text(msg: str) -> bytes:
        m = msg.encode()[:250]
        src = b"payloadid"
        return struct.pack(">B", len(m)) + m + struct.pack(">B", len(src)) + src + struct.pack(">B", 1)

    def _pack(self) -> None:
        """Every data package of the recipe, packed once."""
        cols = np.concatenate([self._cols[RTDE_OUTPUTS[n][1]] for n in self.recipe], axis=1)
        body = cols.astype(">f8").tobytes()
        w = cols.shape[1] * 8
        self._packed = [rtde_packet(RTDE_DATA_PACKAGE, b"\x01" + body[i * w:(i + 1) * w]) for i in range(len(cols))]

    def client_message(self, conn) -> bool:
        kind, _ = read_packet(conn)
        if kind == RTDE_CONTROL_PACKAGE_PAUSE:
            conn.sendall(rtde_packet(kind, struct.pack(">B", 1)))
            return False
        return True

    def frame(self, i: int) -> bytes:
        return self._packed[i]

    def malformed(self, i: int) -> bytes:
        return rtde_packet(RTDE_DATA_PACKAGE, b"\x07" + b"\x00" * 5)  # an unknown recipe, truncated
