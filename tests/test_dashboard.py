"""The dashboard end to end in a real headless browser (Playwright driving Debian's
chromium): a TCP replay in which a 2 kg part is picked (the controller is told 0 kg), the
page shows the new mass and the mismatch, then the source stops and the page shows that
it is reconnecting, keeping the last estimate. No console errors; the screenshot is not
blank. Plus the page's data with many estimates stays thin, and bad input."""

import json
import shutil
import socket
import subprocess
import sys
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from payloadid.dynamics import Dynamics
from payloadid.excitation import ExcitationConfig, design_excitation
from payloadid.live import TcpReplayServer
from payloadid.live.dashboard import WINDOW_POINTS, DashboardState
from payloadid.recording.sources import Block
from payloadid.robots import get_robot
from payloadid.sim import Twin, TwinConfig, payload_link
from payloadid.sim.scenarios import payload_changes
from tests.test_cli_errors import call

EXE = Path(sys.executable).parent / "payloadid"


def _free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.fixture(scope="module")
def pick(tmp_path_factory):
    d = tmp_path_factory.mktemp("dash")
    spec = get_robot("ur5")
    traj = design_excitation(Dynamics(spec), ExcitationConfig(maxiter=5, duration=14.0, periods=2)).trajectory
    twin = Twin(spec, TwinConfig(), seed=21)
    twin.run(traj, None, run=0).write_parquet(d / "unloaded.parquet")
    part = payload_link(2.0, (0.0, 0.0, 0.05))
    rec = payload_changes([twin.run(traj, None, run=1), twin.run(traj, part, run=1)], [0.0, 4.0], [None, part])
    rec.meta["configured_payload"] = {"mass_kg": 0.0, "com_m": [0.0, 0.0, 0.0]}
    rec.write_parquet(d / "pick.parquet")
    return d, rec


def test_dashboard_in_a_browser(pick, tmp_path):
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("Debian's chromium is not installed (.ci/run installs it)")
    sync = pytest.importorskip("playwright.sync_api")
    d, rec = pick
    srv = TcpReplayServer(rec, speed=2.0).start()
    port = _free_port()
    dash = subprocess.Popen([str(EXE), "dashboard", "--source", f"tcp://127.0.0.1:{srv.port}", "--robot", "ur5",
                             "--unloaded", str(d / "unloaded.parquet"), "--port", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    errors = []
    try:
        assert "dashboard on http://127.0.0.1" in dash.stdout.readline()
        with sync.sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, args=[
                "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking",
                "--disable-component-update", "--disable-sync"])
            try:
                tab = browser.new_page(viewport={"width": 1200, "height": 1000})
                tab.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
                tab.on("pageerror", lambda e: errors.append(str(e)))
                tab.goto(f"http://127.0.0.1:{port}/")
                # the part's mass shows once the monitor has reported the pick
                tab.wait_for_function("document.getElementById('events').textContent.includes('mismatch')",
                                      timeout=30000)
                mass = float(tab.inner_text("#mass").split()[0])
                std = float(tab.inner_text("#std").split()[1])
                assert abs(mass - 2.0) <= 2 * std and std < 0.5  # the newest estimate, within its stated 2 std
                pick_line = next(x for x in tab.inner_text("#events").splitlines() if " pick " in x)
                assert abs(float(pick_line.split()[5]) - 2.0) <= 2 * std  # the event: "t = 6.5 s  pick  1.98 kg"
                assert tab.inner_text("#state") == "live"
                assert int(tab.inner_text("#samples")) > 500
                # the window's positions instead of its currents: the stream starts again, history and all
                tab.select_option("#signal", "q")
                tab.wait_for_function("document.getElementById('sigtitle').textContent.startsWith('Joint positions')",
                                      timeout=10000)
                assert tab.evaluate("window_.signal") == "q" and len(tab.evaluate("window_.values")) == 6
                tab.wait_for_function("document.getElementById('events').textContent.includes('mismatch')",
                                      timeout=10000)
                srv.stop()  # the source goes away
                tab.wait_for_function("document.getElementById('state').textContent === 'reconnecting'",
                                      timeout=15000)
                assert "lost" in tab.evaluate("document.body.className")
                assert float(tab.inner_text("#mass").split()[0]) > 1.5  # the last good estimate stays
                shot = tmp_path / "dashboard.png"
                tab.screenshot(path=str(shot), full_page=True)
            finally:
                browser.close()
        import matplotlib.image

        img = matplotlib.image.imread(str(shot))
        assert img.shape[0] > 500 and float(np.std(img[..., :3])) > 0.05  # not blank
        assert errors == []
        state = json.loads(urllib.request.urlopen(f"http://127.0.0.1:{port}/api/state", timeout=5).read())
        assert state["state"] == "reconnecting" and state["info"]["robot"] == "ur5"
        with pytest.raises(urllib.error.HTTPError, match="400"):
            urllib.request.urlopen(f"http://127.0.0.1:{port}/events?signal=torque", timeout=5)
    finally:
        srv.stop()
        dash.terminate()
        dash.wait(10)


def test_ten_minutes_of_history_stay_thin():
    """10 minutes at 125 Hz: the page gets the estimates (2 a second) and a thinned window."""
    st = DashboardState({"robot": "ur5", "source": "x", "method": "window"}, history_s=600, window_s=2.0, hop_s=0.5)
    rate, n = 125.0, int(600 * 125)
    t = np.arange(n) / rate
    for i in range(0, n, 125):
        s = slice(i, i + 125)
        st.on_block(Block(t[s], np.zeros((125, 6)), np.zeros((125, 6)), np.ones((125, 6))))
    for k in range(1200):
        st.on_record({"t": k * 0.5, "mass_kg": 1.0, "mass_std_kg": 0.01, "configured_kg": 1.0, "excitation": 0.2,
                      "event": None})
    msg, cur = st.message((0, 0))
    assert len(msg["estimates"]) == 1200 and len(msg["window"]["t"]) <= WINDOW_POINTS
    assert len(json.dumps(msg)) < 300_000
    msg2, _ = st.message(cur)  # nothing new: only the window and the counts
    assert msg2["estimates"] == [] and len(json.dumps(msg2)) < 30_000
    q, _ = st.message(cur, "q")  # the window's positions instead of its currents
    assert q["window"]["signal"] == "q" and np.all(np.array(q["window"]["values"]) == 0.0)
    assert np.all(np.array(msg2["window"]["values"]) == 1.0)


def test_dashboard_bad_input(pick, tmp_path):
    d, _ = pick
    common = ["--robot", "ur5", "--unloaded", str(d / "unloaded.parquet")]
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen(1)
    try:
        cases = [
            (["--source", "tcp://127.0.0.1:9", *common, "--host", "0.0.0.0"], "only with --allow-remote"),
            (["--source", "tcp://127.0.0.1:9", *common, "--port", str(busy.getsockname()[1])], "is not free"),
            (["--source", "bogus://x", *common, "--port", str(_free_port())], "is not rtde://"),
            ([*common], "give one of --source"),
            (["--recording", str(d / "pick.parquet"), "--report", str(tmp_path), *common], "has no report.html"),
        ]
        for args, msg in cases:
            code, _, err = call("dashboard", *args)
            assert code == 2 and msg in err and "Traceback" not in err, (args, err)
    finally:
        busy.close()


def test_monitor_and_dashboard_take_the_same_live_options():
    """Both commands list the shared options (cli._LIVE) with the same defaults and help,
    --model among them."""
    import typer.main

    from payloadid.cli import _LIVE, app

    cmds = typer.main.get_command(app).commands
    mon = {p.name: p for p in cmds["monitor"].params}
    dash = {p.name: p for p in cmds["dashboard"].params}
    assert "model" in _LIVE
    for name in _LIVE:
        assert name in mon and name in dash, name
        assert (mon[name].default, mon[name].help) == (dash[name].default, dash[name].help), name
