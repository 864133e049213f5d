"""The dashboard: a local web page that shows, live, what the monitor sees: the estimated
mass with its 2-std band over the last minutes, the configured payload, the events, the
joint signals of the window being identified (currents, positions or velocities, chosen
on the page), the stream's counts and latency, and a clear state when the stream is lost.

Read-only: the server has no route that writes anything, and it talks to the robot only
through the monitor's source. A Starlette app on uvicorn; the page gets Server-Sent Events
5 times a second, each with only what is new (estimates, events) and the current window
thinned to at most WINDOW_POINTS points, so ten minutes of history cost the page a few
thousand points. The plotting script ships in the package (static/plot.js): no network.
"""

from __future__ import annotations

import asyncio
import json
import socket
import threading
from collections import deque
from importlib import resources
from pathlib import Path

import numpy as np
import uvicorn
from starlette.applications import Starlette
from starlette.responses import HTMLResponse, JSONResponse, Response, StreamingResponse
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles

from payloadid.errors import PayloadIDError
from payloadid.recording.sources import Block

PUSH_PERIOD_S = 0.2  # the page updates 5 times a second
WINDOW_POINTS = 200  # per joint, of the current window
LATENCY_KEPT = 2000  # recent latencies the percentiles are taken over
WINDOW_SIGNALS = ("current", "q", "qd")  # what the page can plot of the window, by the stream's names


class DashboardState:
    """What the page shows, filled by the monitor's thread, read by the server's."""

    def __init__(self, info: dict, history_s: float = 600.0, window_s: float = 2.0, hop_s: float = 0.5):
        self.info = info
        self.lock = threading.Lock()
        self.history_points = int(history_s / hop_s) + 1
        self.estimates: deque = deque(maxlen=self.history_points)
        self.n_estimates = 0  # ever appended: a page's cursor
        self.events: list[dict] = []
        self.state = "connecting"
        self.window_s = window_s
        self._win_t: deque = deque()
        self._win: deque = deque()  # per sample, the WINDOW_SIGNALS in their order
        self.stats = None  # the monitor's Stats

    def on_record(self, rec: dict) -> None:
        with self.lock:
            if "notice" in rec:
                self.state = {"disconnected": "reconnecting", "reconnected": "live"}.get(rec["notice"], "lost")
                return
            if "excitation" in rec:
                self.estimates.append({k: rec[k] for k in ("t", "mass_kg", "mass_std_kg", "configured_kg",
                                                           "excitation")})
                self.n_estimates += 1
                self.state = "live"
            if rec.get("event"):
                self.events.append(rec["event"])

    def on_block(self, b: Block) -> None:
        with self.lock:
            if self.state == "connecting":
                self.state = "live"
            for t, q, qd, i in zip(b.t, b.q, b.qd, b.current):
                self._win_t.append(float(t))
                self._win.append((i, q, qd))
            while self._win_t and self._win_t[0] < self._win_t[-1] - self.window_s:
                self._win_t.popleft()
                self._win.popleft()

    def ended(self) -> None:
        with self.lock:
            if self.state in ("live", "connecting"):
                self.state = "ended"

    def message(self, cursor: tuple[int, int], signal: str = "current") -> tuple[dict, tuple[int, int]]:
        """What is new for a page that has seen `cursor` (estimates, events), with the window's
        `signal` (one of WINDOW_SIGNALS)."""
        col = WINDOW_SIGNALS.index(signal)
        with self.lock:
            n_est, n_ev = cursor
            first = self.n_estimates - len(self.estimates)  # index of the oldest estimate kept
            new = list(self.estimates)[max(n_est - first, 0):]
            window = None
            if self._win_t:
                t = np.asarray(self._win_t)
                idx = np.unique(np.linspace(0, len(t) - 1, min(len(t), WINDOW_POINTS)).astype(int))
                y = np.asarray([self._win[k][col] for k in idx])
                window = {"t": np.round(t[idx], 4).tolist(), "signal": signal, "values": np.round(y.T, 4).tolist()}
            stats = {"samples": 0, "dropped": 0, "missing": 0, "latency_ms_p50": None, "latency_ms_p99": None}
            if self.stats is not None:
                s = self.stats
                lat = np.asarray(s.latency_ms[-LATENCY_KEPT:])
                stats = {"samples": s.samples, "dropped": s.dropped, "missing": s.missing,
                         "latency_ms_p50": float(np.percentile(lat, 50)) if lat.size else None,
                         "latency_ms_p99": float(np.percentile(lat, 99)) if lat.size else None}
            msg = {"estimates": new, "events": self.events[n_ev:], "window": window, "state": self.state,
                   "info": self.info, "stats": stats, "history_points": self.history_points}
            return msg, (self.n_estimates, len(self.events))


def _static(name: str) -> str:
    return resources.files("payloadid.live").joinpath("static", name).read_text()


def make_app(state: DashboardState, report: Path | None = None) -> Starlette:
    page = _static("dashboard.html")

    async def index(request):
        return HTMLResponse(page)

    async def snapshot(request):
        msg, _ = state.message((0, 0))
        return JSONResponse(msg)

    async def events(request):
        signal = request.query_params.get("signal", "current")
        if signal not in WINDOW_SIGNALS:
            return Response(f"signal must be one of {', '.join(WINDOW_SIGNALS)}", status_code=400)

        async def stream():
            cursor = (0, 0)
            while True:
                if await request.is_disconnected():
                    break
                msg, cursor = state.message(cursor, signal)
                yield f"data: {json.dumps(msg)}\n\n"
                await asyncio.sleep(PUSH_PERIOD_S)
        return StreamingResponse(stream(), media_type="text/event-stream",
                                 headers={"Cache-Control": "no-cache"})

    async def no_report(request):
        return Response("no report: start the dashboard with --report DIR", status_code=404)

    static_dir = resources.files("payloadid.live").joinpath("static")
    routes = [Route("/", index), Route("/api/state", snapshot), Route("/events", events),
              Mount("/static", app=StaticFiles(directory=str(static_dir)), name="static")]
    routes.append(Mount("/report", app=StaticFiles(directory=str(report), html=True), name="report") if report
                  else Route("/report", no_report))
    return Starlette(routes=routes)


def check_bind(host: str, port: int, allow_remote: bool) -> None:
    if host not in ("127.0.0.1", "localhost", "::1") and not allow_remote:
        raise PayloadIDError(f"the dashboard binds {host} only with --allow-remote (anyone who can reach it sees the "
                             "robot's data); the default is 127.0.0.1.")
    s = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM)
    try:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((host, port))
    except OSError as e:
        raise PayloadIDError(f"port {port} on {host} is not free ({e.strerror or e}); give another with --port.") \
            from None
    finally:
        s.close()


def serve(app: Starlette, host: str, port: int) -> None:
    uvicorn.Server(uvicorn.Config(app, host=host, port=port, log_level="warning", lifespan="off")).run()
