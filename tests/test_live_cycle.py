"""TS on the monitor's window (--method ts) against the matching part of an unloaded run of
the robot's cycle: a pick and a drop on the UR5 twin (every default effect, calibrated on a
reference pair) reported with the right mass and an honest std; a window that carries
nothing reads near zero instead of being refused; bad input is one sentence.

The replays come from the MuJoCo twin (payloadid.sim), not from the monitor's code."""

import json

import numpy as np
import pytest

from payloadid.dynamics import Dynamics
from payloadid.errors import PayloadIDError
from payloadid.excitation import ExcitationConfig, design_excitation
from payloadid.identification import TorqueSolution, calibrate
from payloadid.live import Monitor, MonitorConfig
from payloadid.live.cycle import TS_WINDOW_S, TsCycleEstimator, UnloadedCycle
from payloadid.recording.record import Recording
from payloadid.recording.sources import RecordingSource
from payloadid.robots import get_robot
from payloadid.sim import Twin, TwinConfig, payload_link
from payloadid.sim.scenarios import payload_changes

from tests.test_cli_errors import call
from tests.test_neural import labelled_run

SPEC = get_robot("ur5")
PICK, DROP, MASS = 5.0, 14.0, 2.0
# reported once the departure has lasted the hold and the estimate settled: TS's window (4 s)
# + hold (2 s) + one hop, and a little for the estimates' times
REPORT_WITHIN_S = TS_WINDOW_S + 2.0 + 0.5 + 0.1


@pytest.fixture(scope="module")
def cycle(tmp_path_factory):
    d = tmp_path_factory.mktemp("cycle")
    traj = design_excitation(Dynamics(SPEC), ExcitationConfig(maxiter=5, duration=24.0, periods=2)).trajectory
    twin = Twin(SPEC, TwinConfig(), seed=13)
    unloaded = twin.run(traj, None, run=0)
    unloaded.write_parquet(d / "unloaded.parquet")
    cal = calibrate(SPEC, unloaded, twin.run(traj, payload_link(1.0, (0.0, 0.0, 0.05)), run=3), 1.0)
    cal.write(d / "cal.json")
    part = payload_link(MASS, (0.0, 0.02, 0.06))
    runs = [twin.run(traj, None, run=1), twin.run(traj, part, run=1), twin.run(traj, None, run=1)]
    rec = payload_changes(runs, [0.0, PICK, DROP], [None, part, None])
    rec.meta["configured_payload"] = {"mass_kg": 0.0, "com_m": [0.0, 0.0, 0.0]}
    rec.write_parquet(d / "pickdrop.parquet")
    return {"dir": d, "unloaded": unloaded, "cal": cal, "rec": rec}


def test_ts_on_the_window_reports_a_pick_and_a_drop(cycle):
    records = []
    mon = Monitor(RecordingSource(cycle["rec"]), SPEC, None, MonitorConfig(), on_record=records.append,
                  method="ts", unloaded=cycle["unloaded"], calibration=cycle["cal"])
    stats = mon.run()
    assert mon.estimator.window_s == TS_WINDOW_S
    kinds = [e["type"] for e in stats.events if e["type"] in ("pick", "drop")]
    assert kinds == ["pick", "drop"], stats.events
    pick, drop = (e for e in stats.events if e["type"] in ("pick", "drop"))
    assert PICK < pick["t"] <= PICK + REPORT_WITHIN_S and DROP < drop["t"] <= DROP + REPORT_WITHIN_S
    assert abs(pick["mass_kg"] - MASS) < 0.02 * MASS and abs(drop["mass_kg"]) < 0.02 * MASS
    assert [e["type"] for e in stats.events if e["type"] in ("mismatch", "match")] == ["mismatch", "match"]
    # the stated std covers the windows wholly inside one segment
    est = [r for r in records if "excitation" in r]
    truth = [(r["mass_kg"] - (MASS if PICK < r["t"] < DROP else 0.0), r["mass_std_kg"]) for r in est
             if all(not (r["t"] - TS_WINDOW_S - 0.1 < c < r["t"] + 0.1) for c in (PICK, DROP))]
    err, std = np.array(truth).T
    assert len(err) > 15 and np.mean(np.abs(err) <= 2 * std) >= 0.9
    assert all(0 < r["excitation"] <= 1 for r in est)
    json.loads(json.dumps(records, allow_nan=False))


def test_a_window_that_carries_nothing_reads_near_zero(cycle):
    rec = cycle["rec"]
    sel = rec.t < PICK
    empty = Recording(rec.t[sel], {s: v[sel] for s, v in rec.signals.items()}, {"source": "empty", "robot": "ur5"})
    u = UnloadedCycle(cycle["unloaded"]).part(empty)
    ts = TorqueSolution(SPEC, calibration=cycle["cal"], inertia="mass_com", physical=False, allow_empty=True)
    ts.fit(empty, u)
    assert abs(ts.mass_) < 3 * ts.mass_std_ + 0.01
    if ts.mass_ <= 0:
        assert ts.com_ is None and "not positive" in " ".join(ts.warnings_)
    # offline, an empty 'loaded' run with a mass that reads below zero stays an error
    est = TsCycleEstimator(SPEC, cycle["unloaded"], 0.5, rec.rate, calibration=cycle["cal"])
    assert est.ts.get_params()["allow_empty"] is True and TorqueSolution(SPEC).get_params()["allow_empty"] is False


def test_matching_part_finds_the_span_of_the_unloaded_run():
    u = labelled_run(0.0, seed=1, duration=12.0)
    lo = labelled_run(1.0, seed=2, duration=12.0)
    sel = (lo.t >= 3.0) & (lo.t < 5.0)
    part = Recording(lo.t[sel], {s: v[sel] for s, v in lo.signals.items()}, {})
    m = UnloadedCycle(u).part(part, margin_s=0.5)
    # the multi-sine repeats every 8 s: 3-5 s matches there (or 8 s on, past this run's end)
    assert m.t[0] == pytest.approx(2.5, abs=0.05) and m.t[-1] == pytest.approx(5.5, abs=0.05)


def test_ts_cycle_refuses_an_unloaded_run_it_cannot_use(cycle):
    u = cycle["unloaded"]
    with pytest.raises(PayloadIDError, match="was recorded at 125 Hz"):
        TsCycleEstimator(SPEC, u, 0.5, 500.0)
    short = Recording(u.t[u.t < 3.0], {s: v[u.t < 3.0] for s, v in u.signals.items()}, {"source": "short"})
    with pytest.raises(PayloadIDError, match="short lasts"):
        TsCycleEstimator(SPEC, short, 0.5, 125.0)


def test_monitor_method_ts_on_the_command_line(cycle):
    d = cycle["dir"]
    src = "replay:" + str(d / "pickdrop.parquet")
    code, out, err = call("monitor", "--source", src, "--robot", "ur5", "--method", "ts", "--unloaded",
                          str(d / "unloaded.parquet"), "--calibration", str(d / "cal.json"), "--quiet")
    assert code == 0, err
    lines = [json.loads(x) for x in out.splitlines()]
    assert [x["event"]["type"] for x in lines if x.get("event") and x["event"]["type"] in ("pick", "drop")] == \
        ["pick", "drop"]
    cases = [
        (["--method", "ts"], "--method ts needs --unloaded"),
        (["--method", "ts", "--unloaded", str(d / "unloaded.parquet"), "--baseline", str(d / "b.json")],
         "--baseline belongs to --method window"),
        (["--method", "rtls", "--unloaded", str(d / "unloaded.parquet")], "use window or ts"),
    ]
    for args, msg in cases:
        code, _, err = call("monitor", "--source", src, "--robot", "ur5", *args)
        assert code == 2 and msg in err and "Traceback" not in err, (args, err)
        assert len(err.strip().splitlines()) == 1


def test_ts_on_the_window_on_the_real_ur10e(ur10e_data):
    """The real pair (2.805 kg): calibrated on its first half, the second half of the loaded
    log streamed through TS on the window against the whole unloaded log."""
    from payloadid.recording import read_recording
    from payloadid.signal import split_halves

    spec = get_robot("ur10e")
    u = read_recording(ur10e_data / "ur-20_02_19_14harm50sec.csv")
    lo = read_recording(ur10e_data / "ur-20_02_19_14harm50secLoad.csv")
    halves = split_halves(u, lo)
    cal = calibrate(spec, *halves[0], 2.805)
    rec = halves[1][1]
    est = TsCycleEstimator(spec, u, 0.5, rec.rate, calibration=cal)
    m, s = [], []
    for b in RecordingSource(rec, block=10).blocks():
        for e in est.push(b):
            m.append(e.mass_kg)
            s.append(e.mass_std_kg)
    m, s = np.array(m), np.array(s)
    assert m.size > 30
    assert abs(np.median(m) - 2.805) < 0.03 * 2.805 and np.mean(np.abs(m - 2.805) <= 2 * s) >= 0.9


def test_motion_off_the_cycle_warns_and_gives_no_estimate(cycle):
    """From 10 s the arm runs another motion: TS's alignment refuses the windows there."""
    rec = cycle["rec"]
    t = rec.t
    q = rec.signals["q"].copy()
    late = t > 10.0
    q[late] = q[late][::-1]  # the same poses, in another order
    other = Recording(t, {"q": q, "qd": np.gradient(q, t, axis=0), "current": rec.signals["current"]},
                      {"robot": "ur5", "source": "changed"})
    records = []
    Monitor(RecordingSource(other), SPEC, None, MonitorConfig(), on_record=records.append, method="ts",
            unloaded=cycle["unloaded"], calibration=cycle["cal"]).run()
    warnings = [r["warning"] for r in records if "warning" in r and r["warning"]]
    assert 1 <= len(warnings) <= 4, warnings  # a reason once, not once a hop with other figures
    assert any("not runs of the same trajectory" in w for w in warnings)
    est_t = [r["t"] for r in records if "excitation" in r]
    assert est_t and max(est_t) < 10.0 + TS_WINDOW_S
