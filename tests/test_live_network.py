"""The monitor with a trained network (--model): each live estimate is what the model's own
predict gives on the same samples, a burst gets an estimate per hop, motion off the model's
trajectory gives a warning and no estimate, and bad input is one sentence.

The labelled runs are built by hand (tests.test_neural.labelled_run: a multi-sine motion and
a current that depends on the mass), and the physics model's by the MuJoCo twin: what is
tested is the plumbing from stream to network, not what the network learned."""

import json

import numpy as np
import pytest

from payloadid.errors import PayloadIDError
from payloadid.live import Monitor, MonitorConfig
from payloadid.live.network import NetworkEstimator
from payloadid.neural import ESTIMATORS
from payloadid.recording.record import Recording
from payloadid.recording.sources import Block, RecordingSource
from payloadid.robots import get_robot

from tests.test_cli_errors import call
from tests.test_neural import FAST, labelled_run, stronger_drive, training_scales, ur5_calibration

SPEC = get_robot("ur5")


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    d = tmp_path_factory.mktemp("net")
    masses = [0.0, 0.5, 1.0, 1.5, 2.0] * 2
    est = ESTIMATORS["fno_ffnn"](**FAST).fit([labelled_run(m, seed=k) for k, m in enumerate(masses)], masses)
    est.save(d / "m.pt")
    run = labelled_run(1.2, seed=77, duration=12.0)
    run.write_parquet(d / "run.parquet")
    return {"dir": d, "est": est, "run": run}


def _records(model, rec, cfg=None, **kw):
    records = []
    mon = Monitor(RecordingSource(rec, **kw), SPEC, None, cfg or MonitorConfig(), on_record=records.append,
                  model=model["est"])
    stats = mon.run()
    return mon, stats, records


def test_each_live_estimate_is_the_models_predict_on_the_same_samples(model):
    run = model["run"]
    mon, stats, records = _records(model, run)
    est = [r for r in records if "mass_kg" in r and "excitation" in r]
    win = mon.estimator.window_s
    hop = MonitorConfig().hop_s
    # one per hop once the buffer spans the model's window
    assert len(est) == stats.estimates and abs(len(est) - ((run.t[-1] - run.t[0]) - win) / hop) <= 2
    for r in est[::3]:
        sel = (run.t > r["t"] - win) & (run.t <= r["t"] + 1e-9)
        part = Recording(run.t[sel], {s: run.signals[s][sel] for s in ("q", "qd", "current")},
                         {"source": "part", "robot": "ur5"})
        p = model["est"].predict([part])[0]
        assert r["mass_kg"] == pytest.approx(p["mass_kg"], abs=1e-6)
        assert r["mass_std_kg"] == pytest.approx(p["mass_std_kg"], rel=1e-6)
        assert r["com_m"] is None and r["excitation"] is None
    json.dumps(records)  # every record is plain JSON (no NaN)
    assert stats.samples == run.n_samples and stats.dropped == 0


def test_a_burst_gets_an_estimate_per_hop(model):
    run = model["run"]
    _, _, one = _records(model, run)
    _, _, burst = _records(model, run, block=200)  # 4 s of samples at a time
    a = [r["t"] for r in one if "excitation" in r]
    b = [r["t"] for r in burst if "excitation" in r]
    assert abs(len(a) - len(b)) <= 1 and len(b) > 10


def test_motion_off_the_trajectory_warns_and_gives_no_estimate(model):
    run = model["run"]
    t = run.t
    q = run.signals["q"].copy()
    q[t > 6.0] = 0.9 * np.cos(3.1 * t[t > 6.0, None] + np.arange(6))  # another motion from 6 s
    other = Recording(t, {"q": q, "qd": np.gradient(q, t, axis=0), "current": run.signals["current"]},
                      {"robot": "ur5", "source": "changed"})
    _, stats, records = _records(model, other)
    warnings = [r for r in records if "warning" in r]
    assert warnings and "not a run of the trajectory" in warnings[0]["warning"]
    est_t = [r["t"] for r in records if "excitation" in r]
    assert est_t and max(est_t) < 6.0 + 0.6  # nothing once every sample in the window is off it


def test_the_stream_must_run_at_the_models_rate(model):
    with pytest.raises(PayloadIDError, match="trained at 50 Hz"):
        NetworkEstimator(SPEC, model["est"], 0.5, rate=125.0)
    with pytest.raises(PayloadIDError, match="has 5 joints"):
        NetworkEstimator(SPEC, model["est"], 0.5, rate=50.0).push(
            Block(np.zeros(1), np.zeros((1, 5)), np.zeros((1, 5)), np.zeros((1, 5))))


def test_monitor_with_a_model_on_the_command_line(model, tmp_path):
    d = model["dir"]
    src = "replay:" + str(d / "run.parquet")
    code, out, err = call("monitor", "--source", src, "--robot", "ur5", "--model", str(d / "m.pt"))
    assert code == 0, err
    lines = [json.loads(x) for x in out.splitlines()]
    est = [x for x in lines if "excitation" in x]
    assert len(est) > 10 and all(np.isfinite(x["mass_kg"]) for x in est)
    assert "summary" in lines[-1] and lines[-1]["summary"]["estimates"] == len(est)


def test_monitor_with_a_model_bad_input(model, tmp_path):
    d = model["dir"]
    src = "replay:" + str(d / "run.parquet")
    m = str(d / "m.pt")
    # a model that reads signals a stream does not carry
    six = []
    for k, mass in enumerate([0.0, 1.0, 2.0, 0.5]):
        r = labelled_run(mass, seed=k)
        cur = r.signals["current"]
        r.signals.update(control_current=cur, current_target=cur, torque_target=cur)
        six.append(r)
    ESTIMATORS["fno_ffnn"](**{**FAST, "epochs": 1}, signals="6").fit(six, [0.0, 1.0, 2.0, 0.5]).save(tmp_path / "6.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    cal = tmp_path / "cal.json"
    ur5_calibration([1.0] * 6).write(cal)
    cases = [
        (["--robot", "ur10e", "--model", m], "trained on robot 'ur5', not 'ur10e'"),
        (["--robot", "ur5", "--model", str(tmp_path / "6.pt")], "train it with --signals 3"),
        (["--robot", "ur5", "--model", m, "--unloaded", str(d / "run.parquet")], "takes no --unloaded"),
        (["--robot", "ur5", "--model", m, "--baseline", str(tmp_path / "b.json")], "--baseline belongs to"),
        # currents built by hand follow no drive: training found no scales a calibration could be read against
        (["--robot", "ur5", "--model", m, "--calibration", str(cal)], "no drive scales of its training runs"),
        (["--robot", "ur5", "--model", str(tmp_path / "junk.pt")], "not a payloadid model checkpoint"),
        (["--robot", "ur5", "--model", str(tmp_path / "none.pt")], "does not exist"),
        (["--robot", "ur5", "--model", m, "--known", str(d / "run.parquet")], "go together"),
        (["--robot", "ur5", "--model", m, "--known", str(d / "run.parquet"), "--known-mass", "0"],
         "--known-mass must be above 0"),
        (["--robot", "ur5", "--unloaded", str(d / "run.parquet"), "--known", str(d / "run.parquet"),
          "--known-mass", "1"], "--known calibrates a --model"),
    ]
    for args, msg in cases:
        code, _, err = call("monitor", "--source", src, *args)
        assert code == 2 and msg in err and "Traceback" not in err, (args, err)
        assert len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_a_physics_model_follows_a_pick_and_a_drop_on_the_twin(tmp_path):
    """physics_fno takes the torque difference against the unloaded run of its trajectory:
    the live window is matched to its part of that run, and the least squares inside the
    model see the payload come and go."""
    from payloadid.dynamics import Dynamics
    from payloadid.excitation import ExcitationConfig, design_excitation
    from payloadid.sim import Twin, TwinConfig, payload_link
    from payloadid.sim.scenarios import payload_changes

    traj = design_excitation(Dynamics(SPEC), ExcitationConfig(maxiter=5, duration=18.0, periods=2)).trajectory
    twin = Twin(SPEC, TwinConfig.ideal(), seed=5)
    part = payload_link(2.0, (0.0, 0.02, 0.06))
    masses = [0.0, 1.0, 2.0, 3.0]
    train = [twin.run(traj, None if m == 0 else payload_link(m, (0.0, 0.02, 0.06)), run=2 + k)
             for k, m in enumerate(masses)]
    est = ESTIMATORS["physics_fno"](robot="ur5", **{**FAST, "window": 128, "predict_hop": 64}).fit(train, masses)
    runs = [twin.run(traj, None, run=1), twin.run(traj, part, run=1), twin.run(traj, None, run=1)]
    rec = payload_changes(runs, [0.0, 6.0, 12.0], [None, part, None])
    records = []
    mon = Monitor(RecordingSource(rec), SPEC, None, MonitorConfig(), on_record=records.append, model=est)
    mon.run()
    win = mon.estimator.window_s
    est_r = [r for r in records if "excitation" in r]
    inside = [r["mass_kg"] for r in est_r if 6.0 + win < r["t"] < 12.0]
    outside = [r["mass_kg"] for r in est_r if 12.0 + win < r["t"] or r["t"] < 6.0]
    assert len(inside) > 3 and len(outside) > 3
    assert abs(np.median(inside) - 2.0) < 0.3 and abs(np.median(outside)) < 0.3


def test_the_dashboard_takes_a_model(model):
    """The dashboard's state carries a network's records (no COM, no excitation) as plain
    JSON, and its command checks the model as the monitor does."""
    from payloadid.live.dashboard import DashboardState

    st = DashboardState({"robot": "ur5", "source": "x", "method": "fno_ffnn network"})
    mon = Monitor(RecordingSource(model["run"]), SPEC, None, MonitorConfig(), on_record=st.on_record,
                  on_block=st.on_block, model=model["est"])
    mon.run()
    msg, _ = st.message((0, 0))
    assert len(msg["estimates"]) > 10 and all(e["excitation"] is None for e in msg["estimates"])
    json.loads(json.dumps(msg, allow_nan=False))
    code, _, err = call("dashboard", "--recording", str(model["dir"] / "run.parquet"), "--robot", "ur10e",
                        "--model", str(model["dir"] / "m.pt"))
    assert code == 2 and "trained on robot 'ur5', not 'ur10e'" in err and "Traceback" not in err


def test_a_calibrated_model_reads_the_stream_on_its_training_scale(twin_runs):
    """A stream from a drive with k x the training runs' torque per ampere (every current
    divided by k), read through a calibration that says so, gives what the training
    runs' own stream gives, estimate by estimate; with a run of known mass read too
    (read_known, monitor --known), every estimate times its gain."""
    recs, masses = twin_runs
    net = ESTIMATORS["ffnn"](**FAST, signals="3").fit(recs, masses)
    found = training_scales(net)
    k = np.where(np.isfinite(found), [1.1, 0.9, 1.05, 0.95, 1.2, 0.85], 1.0)
    run = recs[4]
    other = stronger_drive(run, k)
    cal = ur5_calibration(np.where(np.isfinite(found), found * k, 1.0), np.isfinite(found))
    plain = _records({"est": net}, run)[2]
    net.use_calibration(cal)
    got = _records({"est": net}, other)[2]
    a = [r["mass_kg"] for r in plain if "excitation" in r]
    b = [r["mass_kg"] for r in got if "excitation" in r]
    assert len(a) == len(b) > 3
    np.testing.assert_allclose(b, a, atol=1e-5)
    # a run of known mass read through the same calibration: every estimate times its gain
    reading = net.predict([other])[0]["mass_kg"]
    net.read_known(other, 1.1 * reading)
    scaled = [r["mass_kg"] for r in _records({"est": net}, other)[2] if "excitation" in r]
    np.testing.assert_allclose(scaled, 1.1 * np.array(b), rtol=1e-6)
