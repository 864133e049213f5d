"""Live monitoring: causal filters, the line protocol, the online estimator and change
detection on twin replays in which the payload changes, the monitor against loopback TCP
and RTDE servers (the real ur_rtde client) with injected faults, and bad input.

The replays come from the MuJoCo twin (payloadid.sim), not from the monitor's code."""

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.test_cli_errors import call

from payloadid.dynamics import Dynamics
from payloadid.errors import PayloadIDError
from payloadid.excitation import ExcitationConfig, design_excitation
from payloadid.identification.design import dynamics_for
from payloadid.live import (
    Baseline, Faults, Monitor, MonitorConfig, OnlineEstimator, TcpReplayServer, TcpSource, parse_line,
)
from payloadid.live.dashboard import check_bind
from payloadid.recording import Recording
from payloadid.recording.sources import Block, RecordingSource
from payloadid.robots import get_robot
from payloadid.signal.causal import CausalLowpass, CausalStates
from payloadid.sim import Twin, TwinConfig, payload_link
from payloadid.sim.scenarios import payload_changes

EXE = Path(sys.executable).parent / "payloadid"
PICK, DROP, MASS = 6.0, 12.0, 2.0
# A change is reported once the departure has lasted the hold and the estimate settled:
# window (2 s) + hold (2 s) at most, plus one hop and the filters' delay.
REPORT_WITHIN_S = 2.0 + 2.0 + 0.5 + 0.1


def test_causal_states_do_not_depend_on_block_size():
    rate, n = 125.0, 400
    t = np.arange(n) / rate
    q = np.stack([np.sin(t), np.cos(2 * t)], axis=1)
    qd = np.stack([np.cos(t), -2 * np.sin(2 * t)], axis=1)
    cur = 0.1 * q
    whole = CausalStates(rate, 2)(t, q, qd, cur)
    s = CausalStates(rate, 2)
    parts = [s(t[i:i + 7], q[i:i + 7], qd[i:i + 7], cur[i:i + 7]) for i in range(0, n, 7)]
    for k in range(5):
        np.testing.assert_allclose(np.concatenate([p[k] for p in parts]), whole[k], atol=1e-12)
    tt, qq, _, qdd, _ = whole
    d = s.delay_s
    inner = tt > 1.0  # past the start-up
    # a slow signal comes out delayed by the stated group delay; qdd is the derivative of qd
    assert np.abs(qq[inner, 0] - np.sin(tt[inner] - d)).max() < 1e-4
    assert np.abs(qdd[inner, 0] + np.sin(tt[inner] - d)).max() < 1e-3


@pytest.mark.parametrize("order", [2, 4])
def test_causal_lowpass_equals_scipy_sosfilt_in_blocks(order):
    import scipy.signal

    x = np.random.default_rng(order).normal(size=(500, 3)) + 5.0
    f = CausalLowpass(125.0, 10.0, order, channels=3)
    y = np.concatenate([f(x[i:i + 7]) for i in range(0, 500, 7)])
    sos = scipy.signal.butter(order, 10.0, fs=125.0, output="sos")
    ref, _ = scipy.signal.sosfilt(sos, x, axis=0, zi=scipy.signal.sosfilt_zi(sos)[:, :, None] * x[0][None, None, :])
    np.testing.assert_allclose(y, ref, atol=1e-12)


def test_causal_lowpass_rejects_a_cutoff_above_nyquist():
    with pytest.raises(Exception, match="half the sample rate"):
        CausalLowpass(125.0, 70.0)


def test_line_protocol_json_csv_and_garbage():
    t, q, qd, cur, p = parse_line(json.dumps({"t": 1.5, "q": [0.1] * 6, "qd": [0] * 6, "current": [1] * 6,
                                              "payload": 2.0, "payload_cog": [0, 0, 0.05]}), 6)
    assert t == 1.5 and q.shape == (6,) and p == (2.0, (0.0, 0.0, 0.05))
    t, q, qd, cur, p = parse_line(",".join(["2.0"] + ["0.5"] * 18), 6)
    assert t == 2.0 and cur[0] == 0.5 and p is None
    for bad in ('{"t": 1, "q": [1, 2]}', "1 2 3", '{"t": 1.0, "q": [0.1, oops', ",".join(["nan"] * 19)):
        with pytest.raises((ValueError, KeyError, TypeError)):
            parse_line(bad, 6)


def test_dynamics_are_not_shared_between_threads():
    spec = get_robot("ur5")
    got = []
    th = threading.Thread(target=lambda: got.append(dynamics_for(spec)))
    th.start()
    th.join()
    assert dynamics_for(spec) is dynamics_for(spec) and got[0] is not dynamics_for(spec)


@pytest.fixture(scope="module")
def replays(tmp_path_factory):
    """UR5 twin with every default effect: an unloaded run (the baseline), and a run in which
    a 2 kg part is picked at 6 s and dropped at 12 s (three runs of one trajectory joined)."""
    d = tmp_path_factory.mktemp("live")
    spec = get_robot("ur5")
    traj = design_excitation(Dynamics(spec), ExcitationConfig(maxiter=5, duration=18.0, periods=2)).trajectory
    twin = Twin(spec, TwinConfig(), seed=11)
    unloaded = twin.run(traj, None, run=0)
    unloaded.write_parquet(d / "unloaded.parquet")
    part = payload_link(MASS, (0.0, 0.02, 0.06))
    runs = [twin.run(traj, None, run=1), twin.run(traj, part, run=1), twin.run(traj, None, run=1)]
    rec = payload_changes(runs, [0.0, PICK, DROP], [None, part, None])
    rec.meta["configured_payload"] = {"mass_kg": 0.0, "com_m": [0.0, 0.0, 0.0]}
    rec.write_parquet(d / "pickdrop.parquet")
    return {"dir": d, "spec": spec, "baseline": Baseline.fit(spec, unloaded), "rec": rec, "unloaded": unloaded}


def _check_pick_and_drop(events, schedule_std_ok=True):
    kinds = [e["type"] for e in events if e["type"] in ("pick", "drop")]
    assert kinds == ["pick", "drop"], events
    pick, drop = (e for e in events if e["type"] in ("pick", "drop"))
    assert PICK < pick["t"] <= PICK + REPORT_WITHIN_S and DROP < drop["t"] <= DROP + REPORT_WITHIN_S
    assert abs(pick["mass_kg"] - MASS) < 0.05 * MASS and abs(drop["mass_kg"]) < 0.05
    # the configured payload is 0: carrying the part is a mismatch, the drop ends it
    assert [e["type"] for e in events if e["type"] in ("mismatch", "match")] == ["mismatch", "match"]


def test_monitor_reports_a_pick_and_a_drop_with_the_new_mass(replays):
    records = []
    mon = Monitor(RecordingSource(replays["rec"]), replays["spec"], replays["baseline"], on_record=records.append)
    stats = mon.run()
    _check_pick_and_drop(stats.events)
    assert stats.samples == replays["rec"].n_samples and stats.dropped == 0 and stats.late == 0
    est = [r for r in records if "mass_kg" in r and "excitation" in r]
    assert len(est) == stats.estimates > 20 and all(0 <= r["excitation"] <= 1 for r in est)
    # coverage of the stated std on windows that lie wholly in one segment
    truth = []
    for r in est:
        t = r["t"]
        clean = all(not (t - 2.2 < c < t + 0.1) for c in (PICK, DROP)) and t > 2.5
        if clean:
            truth.append((r["mass_kg"] - (MASS if PICK < t < DROP else 0.0), r["mass_std_kg"]))
    err, std = np.array(truth).T
    assert len(err) > 15 and np.mean(np.abs(err) <= 2 * std) >= 0.9


def test_a_burst_gets_an_estimate_per_hop(replays):
    """A stall then the whole backlog at once: each hop of it gets its own estimate, at its time."""
    rec = replays["rec"]
    est = OnlineEstimator(replays["spec"], replays["baseline"], 2.0, 0.5)
    burst = est.push(Block(rec.t, rec["q"], rec["qd"], rec["current"]))
    steady = OnlineEstimator(replays["spec"], replays["baseline"], 2.0, 0.5)
    paced = [e for b in RecordingSource(rec, block=1).blocks() for e in steady.push(b)]
    t = np.array([e.t for e in burst])
    assert len(burst) == len(paced) > 20 and np.all(np.abs(np.diff(t) - 0.5) < 0.15)  # rows every 48 ms, gaps
    tp = np.array([e.t for e in paced])
    np.testing.assert_allclose(t, tp, atol=0.2)  # a gap in the recording may shift one by a few rows
    steady = np.array([all(not (x - 2.5 < c < x + 0.2) for c in (PICK, DROP)) for x in t])
    assert steady.sum() > 10  # away from the changes the windows a few rows apart agree
    np.testing.assert_allclose(np.array([e.mass_kg for e in burst])[steady],
                               np.array([e.mass_kg for e in paced])[steady], atol=0.05)


def test_a_gap_in_the_stream_costs_estimates_not_accuracy(replays):
    """Samples lost mid-stream (a reconnection): the filters restart after the gap without
    running across it, no hop gets two estimates, and no estimate comes from a window the
    gap has mostly emptied. Blocks of 8 leave samples staged when the gap comes."""
    rec = replays["rec"]
    gone = (rec.t > 2.6) & (rec.t < 3.8)
    cut = Recording(rec.t[~gone], {k: v[~gone] for k, v in rec.signals.items()}, dict(rec.meta), [])
    records = []
    stats = Monitor(RecordingSource(cut, block=8), replays["spec"], replays["baseline"], on_record=records.append,
                    configured=(0.0, (0, 0, 0))).run()
    _check_pick_and_drop(stats.events)
    t = np.array([r["t"] for r in records if "excitation" in r])
    m = np.array([r["mass_kg"] for r in records if "excitation" in r])
    assert np.all(np.diff(t) >= 0.25)  # at most one estimate per hop
    assert not np.any((t > 3.8) & (t < 3.8 + 0.7 * 2.0))  # the window refills first
    before = t < PICK
    assert before.sum() >= 2 and np.abs(m[before]).max() < 0.15  # nothing carried: no garbage from the jump
    assert stats.missing > 100


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.integers(1, 60), st.integers(0, 200)), min_size=5, max_size=40))
def test_blocks_and_gaps_of_any_size_give_one_finite_estimate_per_hop(replays, parts):
    """The stream cut into blocks of random sizes, each followed by a random number of lost
    samples: the monitor never fails, and its estimates are finite, in time order, at most
    one per hop."""
    rec = replays["rec"]
    keep = np.zeros(rec.n_samples, bool)
    i = 0
    for size, lost in parts:
        keep[i:i + size] = True
        i += size + lost
    cut = Recording(rec.t[keep], {k: v[keep] for k, v in rec.signals.items()}, dict(rec.meta), [])
    records = []
    Monitor(RecordingSource(cut, block=7), replays["spec"], replays["baseline"], on_record=records.append).run()
    est = [r for r in records if "excitation" in r]
    t = np.array([r["t"] for r in est])
    assert np.all(np.diff(t) >= 0.25) and all(np.isfinite(r["mass_kg"]) and r["mass_std_kg"] > 0 for r in est)


def test_a_tool_change_while_polishing_on_the_kr20():
    """Seed 1's dynamic scenario 3 (polishing on the KR20: reciprocating stroke at 0.4 g, a
    contact load fluctuating +-2 kg at 1 Hz) with the tool changed from 5 to 15 kg at 12 s."""
    from payloadid.sim import PROTOCOLS
    from payloadid.sim.scenarios import contact_force, scale_to_peak_acceleration

    spec = get_robot("kuka_kr20")
    sc = PROTOCOLS["seed1-dynamic"].scenarios[2]
    assert sc.name == "polishing"
    base = design_excitation(Dynamics(spec), ExcitationConfig(duration=24.0, maxiter=5, reciprocating=True)).trajectory
    traj = scale_to_peak_acceleration(spec, base, sc.accel_g[0])
    twin = Twin(spec, TwinConfig(), seed=5)
    unloaded = twin.run(traj, None, run=0)
    force = contact_force(sc.load_fluctuation, sc.fluctuation_hz, 0.3)
    a, b = payload_link(5.0, (0, 0, 0.1)), payload_link(15.0, (0, 0, 0.1))
    rec = payload_changes([twin.run(traj, a, run=1, flange_force=force), twin.run(traj, b, run=1, flange_force=force)],
                          [0.0, 12.0], [a, b])
    stats = Monitor(RecordingSource(rec), spec, Baseline.fit(spec, unloaded), configured=(5.0, (0, 0, 0.1))).run()
    picks = [e for e in stats.events if e["type"] in ("pick", "drop")]
    assert len(picks) == 1 and picks[0]["type"] == "pick", stats.events
    e = picks[0]
    assert 12.0 < e["t"] <= 12.0 + REPORT_WITHIN_S
    assert abs(e["mass_kg"] - 15.0) < min(0.1 * 15.0, 2 * e["mass_std_kg"])


def test_a_constant_payload_raises_no_event(replays):
    mon = Monitor(RecordingSource(replays["unloaded"]), replays["spec"], replays["baseline"], configured=(0.0, (0, 0, 0)))
    stats = mon.run()
    assert stats.events == [] and stats.estimates > 20


def test_a_motion_that_hardly_excites_widens_the_interval(replays):
    """The arm held still: the estimate's std is wide rather than confidently wrong."""
    spec, base = replays["spec"], replays["baseline"]
    rec = replays["unloaded"]
    n = 600
    still = {k: np.repeat(v[:1], n, axis=0) for k, v in rec.signals.items()}
    still["qd"] = np.zeros_like(still["qd"])
    from payloadid.recording import Recording

    r = Recording(np.arange(n) / rec.rate, still, {"source": "still"})
    est = OnlineEstimator(spec, base, 2.0, 0.5)
    out = [e for b in RecordingSource(r, block=25).blocks() for e in est.push(b)]
    moving = OnlineEstimator(spec, base, 2.0, 0.5)
    out_m = [e for b in RecordingSource(rec, block=25).blocks() for e in moving.push(b)]
    assert out[-1].excitation < 0.5 * np.median([e.excitation for e in out_m])
    assert out[-1].mass_std_kg > 3 * np.median([e.mass_std_kg for e in out_m[4:]])
    assert abs(out[-1].mass_kg) < 3 * out[-1].mass_std_kg


def test_monitor_survives_tcp_faults_and_counts_what_it_lost(replays):
    """The server drops the connection once, sends a malformed line, stalls and bursts; the
    monitor reconnects, counts each loss and still reports the pick and the drop."""
    rec = replays["rec"]
    faults = Faults(drop_at=300, malformed_at=(500, 501), stall_at=1200, stall_s=0.6, burst_at=1800, burst=100)
    with TcpReplayServer(rec, speed=4.0, faults=faults) as srv:
        src = TcpSource("127.0.0.1", srv.port, 6)
        cfg = MonitorConfig(retries=3, backoff_s=0.2)
        mon = Monitor(src, replays["spec"], replays["baseline"], cfg, configured=(0.0, (0, 0, 0)))
        th = threading.Thread(target=lambda: (srv.done.wait(60), time.sleep(0.2), mon.stop()))
        th.start()
        stats = mon.run()
        th.join()
    # one drop mid-stream, one reconnection; the server's close at the end adds attempts that find nobody
    assert sum(m.get("notice") == "reconnected" for m in stats.messages) == 1
    assert stats.reconnects >= 1 and stats.malformed == 2
    assert stats.missing >= 2 + 1  # the malformed samples and the ones sent while nobody listened
    assert stats.samples + stats.missing >= rec.n_samples - 5
    assert any(m.get("notice") == "disconnected" for m in stats.messages)
    assert any(m.get("notice") == "reconnected" for m in stats.messages)
    _check_pick_and_drop(stats.events)


def _free(port: int) -> bool:
    try:
        check_bind("127.0.0.1", port, allow_remote=False)
        return True
    except PayloadIDError:
        return False


def test_monitor_over_rtde_with_the_real_ur_rtde_client(replays, tmp_path):
    """payloadid serve-rtde plays the replay; payloadid monitor reads it with ur_rtde's
    RTDEReceiveInterface (port 30004), end to end through the command line."""
    pytest.importorskip("rtde_receive")
    if not _free(30004):
        pytest.skip("port 30004 is taken on this machine")
    d = replays["dir"]
    srv = subprocess.Popen([str(EXE), "serve-rtde", "--replay", str(d / "pickdrop.parquet"), "--speed", "1.0"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert "serving" in srv.stdout.readline()
        out = tmp_path / "live.jsonl"
        r = subprocess.run([str(EXE), "monitor", "--source", "rtde://127.0.0.1", "--robot", "ur5", "--unloaded",
                            str(d / "unloaded.parquet"), "--retries", "1", "--quiet", "--out", str(out)],
                           capture_output=True, text=True, timeout=120)
    finally:
        srv.terminate()
        srv.wait(10)
    assert r.returncode == 0, r.stderr[-2000:]
    summary = json.loads(r.stdout.strip().splitlines()[-1])["summary"]
    assert summary["samples"] > 0.8 * replays["rec"].n_samples
    _check_pick_and_drop(summary["events"])
    lines = [json.loads(x) for x in out.read_text().splitlines()]
    assert sum("mass_kg" in x and "excitation" in x for x in lines) == summary["estimates"]
    # the configured payload comes from the controller over RTDE
    assert all(x.get("configured_kg") == 0.0 for x in lines if "excitation" in x)


def run(*args):
    return subprocess.run([str(EXE), *args], capture_output=True, text=True, timeout=120)


def test_monitor_bad_input(replays, tmp_path):
    d = replays["dir"]
    common = ["--robot", "ur5", "--unloaded", str(d / "unloaded.parquet")]
    cases = [
        (["--source", "tcp://127.0.0.1:1", *common, "--retries", "0"], "delivered no samples"),
        (["--source", "ftp://x", *common], "is not rtde://"),
        (["--source", "tcp://127.0.0.1", *common], "needs a port"),
        (["--source", "rtde://127.0.0.1", "--robot", "kuka_kr20", "--unloaded", str(d / "unloaded.parquet")],
         "not a UR arm"),
        (["--source", "replay:" + str(d / "pickdrop.parquet"), "--robot", "ur5"], "give one of --unloaded"),
        (["--source", "replay:" + str(d / "pickdrop.parquet"), "--robot", "ur10e", "--unloaded",
          str(d / "unloaded.parquet")], "recorded on robot 'ur5'"),
        (["--source", "replay:" + str(d / "pickdrop.parquet"), *common, "--hop", "5"], "must not exceed"),
    ]
    r = run("monitor", *cases[0][0])  # an unreachable host through the installed command ...
    assert r.returncode == 2 and cases[0][1] in r.stderr and "Traceback" not in r.stderr, r.stderr
    for args, msg in cases[1:]:  # ... the rest in-process
        code, _, err = call("monitor", *args)
        assert code == 2 and msg in err and "Traceback" not in err, (args, err)
        assert len(err.strip().splitlines()) == 1
    base = tmp_path / "b.json"
    code, _, err = call("monitor", "--source", "replay:" + str(d / "pickdrop.parquet"), *common, "--save-baseline",
                        str(base), "--quiet")
    assert code == 0 and json.loads(base.read_text())["robot"] == "ur5"
    code, _, err = call("monitor", "--source", "replay:" + str(d / "pickdrop.parquet"), "--robot", "ur10e",
                        "--baseline", str(base))
    assert code == 2 and "fitted on robot 'ur5'" in err


def test_a_stream_at_another_rate_than_the_baseline_is_refused(replays):
    rec = replays["rec"]
    from payloadid.recording import Recording

    fast = Recording(rec.t / 4, dict(rec.signals), dict(rec.meta))  # 500 Hz
    with pytest.raises(Exception, match="the baseline was fitted at 125 Hz"):
        Monitor(RecordingSource(fast), replays["spec"], replays["baseline"]).run()


def test_monitor_options_take_their_defaults_from_the_config():
    import typer.main

    from payloadid.cli import app

    cmd = typer.main.get_command(app).commands["monitor"]
    opts = {p.name: p.default for p in cmd.params}
    c = MonitorConfig()
    assert (opts["window"], opts["hop"], opts["k"], opts["hold"], opts["retries"], opts["min_change"]) == \
        (c.window_s, c.hop_s, c.k, c.hold_s, c.retries, c.min_change_kg)
