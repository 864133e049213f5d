"""The twin of a user's robot: the real-arm effects of the twin, the statistics fit-twin
measures, the trajectory replayed from a log, and the commands. Synthetic logs here are
built by hand (numpy and Pinocchio's inverse dynamics), not by the twin or the fit."""

import json

import numpy as np
import pytest

from payloadid.dynamics import Dynamics
from payloadid.errors import PayloadIDError
from payloadid.excitation import FourierTrajectory
from payloadid.identification.twinfit import (clock_stats, compare, decimals, fit_links, fit_twin, rest_segments,
                                              run_stats)
from payloadid.recording.record import Recording
from payloadid.robots import get_robot
from payloadid.robots.spec import Link
from payloadid.sim import SplineTrajectory, Twin, TwinConfig, read_twin, trajectory_from
from payloadid.sim.twin import arm_spec

from tests.test_cli_errors import call

SPEC = get_robot("ur10e")
K = SPEC.torque_per_amp()
FC = np.array([14.0, 11.0, 5.0, 2.5, 3.0, 2.5])  # N.m, the order of a real UR10e's
FV = np.array([18.0, 16.0, 8.0, 2.7, 2.1, 2.8])  # N.m s/rad
SIGMA = np.array([0.08, 0.09, 0.05, 0.02, 0.03, 0.02])  # A
RHO = 0.7


def logger_clock(duration, period=0.0107, tick=0.002):
    """A logger of mean period `period` reading a controller of period `tick`."""
    k = np.arange(int(duration / period))
    return np.unique(np.ceil(k * period / tick - 1e-9)) * tick


def synthetic_log(seed=0, held=(), duration=22.0, spec=SPEC):
    """Rest 2 s, a smooth multi-sine motion, rest 3 s; current = (inverse dynamics of `spec` +
    Coulomb + viscous) / k + AR(1) noise; four decimals like a UR log."""
    rng = np.random.default_rng(seed)
    t = logger_clock(duration)
    a, b = np.clip((t - 2.0) / 1.5, 0, 1), np.clip((duration - 3.0 - t) / 1.5, 0, 1)
    step = lambda x: x**3 * (10 - 15 * x + 6 * x**2)  # noqa: E731  smooth to the second derivative
    dstep = lambda x: 30 * x**2 * (1 - x) ** 2  # noqa: E731
    env = step(a) * step(b)
    denv = (dstep(a) * step(b) - step(a) * dstep(b)) / 1.5
    w = 2 * np.pi / np.array([4.0, 5.0, 3.0, 2.5, 3.5, 2.0])
    amp = np.array([0.8, 0.4, 0.6, 0.8, 0.8, 1.0])
    amp[list(held)] = 0.0
    s, c = np.sin(np.outer(t, w)), np.cos(np.outer(t, w))
    q = np.asarray(SPEC.home) + amp * env[:, None] * s
    qd = amp * (denv[:, None] * s + env[:, None] * w * c)
    qdd = np.gradient(qd, t, axis=0)
    tau = Dynamics(spec).rnea(q, qd, qdd)
    e = rng.standard_normal(q.shape)
    for k in range(1, e.shape[0]):
        e[k] = RHO * e[k - 1] + np.sqrt(1 - RHO**2) * e[k]
    current = (tau + FC * np.sign(qd) * (np.abs(qd) > 1e-6) + FV * qd) / K + SIGMA * e
    sig = {"q": q, "qd": qd, "current": current}
    return Recording(t, {k: np.round(v, 4) for k, v in sig.items()}, {"source": f"synthetic-{seed}"})


def test_clock_stats_of_a_logger_on_controller_ticks():
    t = logger_clock(30.0)
    st = clock_stats(t)
    assert st["clock_tick_s"] == pytest.approx(0.002, abs=1e-6)
    assert st["clock_period_s"] == pytest.approx(0.0107, rel=2e-3)
    assert st["long_step_share"] == pytest.approx(np.mean(np.diff(t) > 0.0105), abs=1e-9)
    assert st["drop_share"] == 0.0


def test_decimals_and_rests():
    assert decimals(np.round(np.linspace(-2, 2, 101) * np.pi, 4)) == 4
    assert decimals(np.array([1.0, 2.0, -3.0])) == 0
    assert decimals(np.random.default_rng(0).standard_normal(100)) is None
    rec = synthetic_log()
    segs = rest_segments(rec.t, rec.signals["qd"])
    assert len(segs) == 2
    assert rec.t[segs[0][1] - 1] < 2.0 and rec.t[segs[1][0]] > 19.0


def test_run_stats_recover_friction_noise_and_correlation():
    rec = synthetic_log()
    st = run_stats(SPEC, rec, K)
    np.testing.assert_allclose(st["coulomb_nm"], FC, rtol=0.08, atol=0.3)
    np.testing.assert_allclose(st["viscous_nms"], FV, rtol=0.12, atol=0.3)
    np.testing.assert_allclose(st["noise_rest_a"], SIGMA, rtol=0.3)
    assert np.all(np.abs(st["ar1_rest"] - RHO) < 0.2)
    assert np.all(st["standstill_a"] < 3 * SIGMA)  # nothing held beyond gravity: the log has no stick
    assert st["decimals"] == 4 and st["clock_tick_s"] == pytest.approx(0.002, abs=1e-6)


def other_arm():
    """The UR10e with links and rotor inertias changed by hand: heavier upper arm and forearm,
    the forearm's COM 3 cm further out, the wrist-1 link 40 % heavier, rotor inertias doubled."""
    from dataclasses import replace

    links = list(SPEC.links)
    for j, scale, dz in ((1, 1.25, 0.0), (2, 1.3, 0.03), (3, 1.4, 0.0)):
        l = links[j]
        links[j] = Link(l.name, l.mass * scale, (l.com[0], l.com[1], l.com[2] + dz), l.inertia)
    joints = tuple(replace(j, armature=2 * j.armature) for j in SPEC.joints)
    return replace(SPEC.with_links(links), joints=joints)


def test_fit_links_finds_the_arms_own_rigid_body():
    """Logs of an arm whose links differ from the published ones: the fitted body predicts that
    arm's torque on a motion it was not fitted on several times better than the published one."""
    arm = other_arm()
    own, armature, rep = fit_links(SPEC, [synthetic_log(1, spec=arm), synthetic_log(2, spec=arm)], K)
    fitted = arm_spec(SPEC, TwinConfig(links=own, armature=armature))
    t = np.linspace(0, 8, 800)
    w = 2 * np.pi / np.array([3.1, 4.3, 2.7, 3.3, 2.9, 2.3])
    q = np.asarray(SPEC.home) + 0.5 * np.sin(np.outer(t, w) + 1.0)
    qd = 0.5 * w * np.cos(np.outer(t, w) + 1.0)
    qdd = -0.5 * w**2 * np.sin(np.outer(t, w) + 1.0)
    truth = Dynamics(arm).rnea(q, qd, qdd)
    err = lambda s: np.sqrt(np.mean((Dynamics(s).rnea(q, qd, qdd) - truth) ** 2, 0))  # noqa: E731
    before, after = err(SPEC), err(fitted)
    assert np.all(after[:3] < 0.3 * before[:3]), (before, after)
    assert np.all(after < before + 0.05)
    pub, fit = np.array(rep["held_out_rms_nm"]["published"]), np.array(rep["held_out_rms_nm"]["fitted"])
    assert np.all(fit[:3] < pub[:3]) and np.all(fit[1:3] < 0.5 * pub[1:3])  # joint 1: at the noise already
    for l in own:  # every fitted link is a rigid body MuJoCo and Pinocchio accept
        Link("check", l[0], tuple(l[1:4]), tuple(l[4:]))


def test_twin_takes_the_arms_own_links():
    own = tuple((l.mass, *l.com, *l.inertia) for l in SPEC.links)
    same = Twin(SPEC, TwinConfig(perturbation=0.0, links=own, armature=[j.armature for j in SPEC.joints]))
    assert same.true_spec == SPEC
    other = Twin(SPEC, TwinConfig(perturbation=0.0, links=own[:3] + ((9.0, 0, 0, 0.1, 0.1, 0.1, 0.1, 0, 0, 0),) + own[4:]))
    assert other.true_spec.links[3].mass == 9.0 and other.known_spec == other.true_spec
    with pytest.raises(PayloadIDError, match="links"):
        TwinConfig(links=((1.0, 0.0),))
    with pytest.raises(PayloadIDError, match="links has 2 entries"):
        Twin(SPEC, TwinConfig(links=own[:2]))


def test_fit_twin_names_the_joint_that_does_not_move():
    with pytest.raises(PayloadIDError, match="joint 6"):
        fit_twin(SPEC, [synthetic_log(held=(5,))], refine=False)


def test_fit_twin_on_synthetic_logs_sets_the_twin():
    cfg, rep = fit_twin(SPEC, [synthetic_log(1), synthetic_log(2)], refine=False)
    np.testing.assert_allclose(cfg.coulomb_nm, FC, rtol=0.1, atol=0.3)
    np.testing.assert_allclose(cfg.noise_rest, SIGMA, rtol=0.3)
    assert cfg.clock_tick == pytest.approx(0.002, abs=1e-6) and cfg.log_decimals == 4
    assert rep["gain_source"] == "nominal"  # no target current or torque in these logs
    np.testing.assert_allclose(cfg.gain_scales, 1.0)
    twin = Twin(SPEC, cfg, seed=0)  # a fitted twin runs
    rec = twin.run(FourierTrajectory(np.asarray(SPEC.home), np.zeros((6, 1)), np.zeros((6, 1)), 1.0, 1.0), None)
    assert np.all(np.diff(rec.t) > 0)


def test_trajectory_from_a_recording_replays_the_motion():
    rec = synthetic_log()
    traj, rep = trajectory_from(rec)
    assert max(rep["position_rms_rad"]) < 2e-4
    q, qd, _ = traj.evaluate(np.array([1.0, 10.0]))
    np.testing.assert_allclose(qd[0], 0.0)  # the rest is held exactly
    np.testing.assert_allclose(q[0], rec.signals["q"][rec.t < 1.5].mean(0), atol=1e-4)
    k = np.searchsorted(rec.t, 10.0)
    np.testing.assert_allclose(qd[1], rec.signals["qd"][k] + (10.0 - rec.t[k]) * (rec.signals["qd"][k + 1] - rec.signals["qd"][k]) / (rec.t[k + 1] - rec.t[k]), atol=0.01)
    back = SplineTrajectory.from_dict(json.loads(json.dumps(traj.to_dict())))
    t = np.linspace(0, traj.duration, 333)
    for a, b in zip(traj.evaluate(t), back.evaluate(t)):
        np.testing.assert_allclose(a, b)


HOLD = FourierTrajectory(np.asarray(SPEC.home), np.zeros((6, 1)), np.zeros((6, 1)), 2.0, 2.0)
MOVE = FourierTrajectory(np.asarray(SPEC.home), 0.3 * np.eye(6, 2), 0.2 * np.eye(6, 2)[::-1], 4.0, 4.0)


def test_twin_clock_stamps_fall_on_controller_ticks_and_decimals_hold():
    cfg = TwinConfig(clock_period=0.0107, clock_tick=0.002, log_decimals=4, drop_rate=0.0)
    rec = Twin(SPEC, cfg, seed=0).run(MOVE, None)
    steps = np.diff(rec.t)
    np.testing.assert_allclose(steps / 0.002, np.round(steps / 0.002), atol=1e-6)
    assert steps.mean() == pytest.approx(0.0107, rel=0.01)
    for v in rec.signals.values():
        np.testing.assert_allclose(v * 1e4, np.round(v * 1e4), atol=1e-6)


def test_twin_ripple_gain_scales_and_target_compensation():
    gear = np.array([j.gear_ratio for j in SPEC.joints])
    coef = np.array([[0.3, -0.2, 0.1, 0.05]] * 6)  # (sin, cos) at 1 x and 2 x the gear ratio
    scales = np.array([1.2, 1.1, 0.9, 1.0, 1.05, 0.95])
    base = TwinConfig.ideal()
    plain = Twin(SPEC, base, seed=0).run(MOVE, None)
    rip = Twin(SPEC, base.with_(ripple_nm=tuple(map(tuple, coef))), seed=0).run(MOVE, None)
    q = plain.signals["q"]
    expected = sum(coef[:, 2 * o] * np.sin((o + 1) * gear * q) + coef[:, 2 * o + 1] * np.cos((o + 1) * gear * q)
                   for o in range(2))
    k_true = Twin(SPEC, base, seed=0).kt_true * Twin(SPEC, base, seed=0).eta_motoring
    np.testing.assert_allclose((rip.signals["current"] - plain.signals["current"]) * k_true, expected, atol=1e-6)
    scaled = Twin(SPEC, base.with_(gain_scales=tuple(scales)), seed=0).run(MOVE, None)
    np.testing.assert_allclose(scaled.signals["current"] * scales, plain.signals["current"], rtol=1e-6, atol=1e-9)
    tc, tv = (3.0,) * 6, (2.0,) * 6
    comp = Twin(SPEC, base.with_(target_coulomb_nm=tc, target_viscous_nms=tv, controller_gain_scales=tuple(scales)),
                seed=0).run(MOVE, None)
    s = comp.signals
    want = (s["torque_target"] + 3.0 * np.tanh(s["qd_target"] / 0.01) + 2.0 * s["qd_target"]) / (K * scales)
    np.testing.assert_allclose(s["current_target"], want, rtol=1e-9, atol=1e-12)


def test_twin_noise_per_joint_is_correlated_as_set():
    sig, rho = (0.05, 0.1, 0.02, 0.01, 0.03, 0.02), (0.9, 0.5, 0.0, 0.7, 0.8, 0.3)
    cfg = TwinConfig.ideal().with_(noise_rest=sig, noise_ar1_joints=rho)
    long_hold = FourierTrajectory(np.asarray(SPEC.home), np.zeros((6, 1)), np.zeros((6, 1)), 40.0, 40.0)
    rec = Twin(SPEC, cfg, seed=0).run(long_hold, None)
    e = rec.signals["current"] - rec.signals["current"].mean(0)
    np.testing.assert_allclose(e.std(0), sig, rtol=0.25)
    np.testing.assert_allclose((e[1:] * e[:-1]).mean(0) / e.var(0), rho, atol=0.08)


def test_stuck_arm_holds_no_more_than_its_friction():
    cfg = TwinConfig(coulomb_nm=tuple(FC), viscous_nms=tuple(FV), stick=True, pd_integral=5.0, current_noise=0.0,
                     perturbation=0.0, gain_error=0.0, efficiency_braking=None, stribeck=0.0, load_friction=0.0)
    stop = FourierTrajectory(np.asarray(SPEC.home), 0.3 * np.ones((6, 1)), np.zeros((6, 1)), 4.0, 3.0)
    rec = Twin(SPEC, cfg, seed=0).run(stop, None, rest=0.0)
    twin = Twin(SPEC, cfg, seed=0)
    held = rec.signals["current"][-1] * twin.kt_true * twin.eta_motoring
    g = Dynamics(SPEC).rnea(rec.signals["q"][-1:], np.zeros((1, 6)), np.zeros((1, 6)))[0]
    assert np.all(np.abs(held - g) <= 1.05 * FC + 0.5)


@pytest.mark.slow
def test_real_ur10e_twin_fits_and_validates_on_a_run_it_did_not_see(ur10e_data):
    """fit-twin on eight unloaded runs, validate-twin on the ninth (same command as docs/TWIN.md)."""
    from payloadid.recording import read_recording

    runs = sorted(p for p in ur10e_data.glob("ur-*.csv") if "Load" not in p.name and "02_19" not in p.name)
    cfg, rep = fit_twin(SPEC, [read_recording(p) for p in runs], names=[p.name for p in runs])
    rows = compare(SPEC, cfg, read_recording(ur10e_data / "ur-20_02_19_14harm50sec.csv"),
                   {**rep["range"], **rep["range_clock"]})
    told = [r for r in rows if r["ok"] is not None]
    assert sum(r["ok"] for r in told) >= 0.85 * len(told)
    # every statistic of the real-vs-twin comparison the twin was built against (docs/TWIN.md): friction,
    # noise while moving and its correlation at rest, the controller's gain and compensation on every
    # joint, the clock and decimals; the ripple on joint 1 and the standstill current on joint 2
    every_row = ("coulomb_nm", "viscous_nms", "noise_moving_a", "ar1_rest", "controller_gain", "target_coulomb_nm",
                 "target_viscous_nms", "clock_period_s", "clock_tick_s", "long_step_share", "drop_share", "decimals")
    for key in every_row:
        assert [r["ok"] for r in rows if r["stat"] == key] and all(r["ok"] for r in rows if r["stat"] == key), key
    for key, joint in (("ripple_nm", 1), ("standstill_a", 2)):
        assert [r["ok"] for r in rows if r["stat"] == key and r["joint"] == joint] == [True], key


def test_cli_twin_errors(tmp_path):
    twin = tmp_path / "twin.json"
    twin.write_text(json.dumps({"kind": "payloadid twin", "robot": "ur10e", "config": {}, "report": {}}))
    assert read_twin(twin)[0] == "ur10e"
    code, _, err = call("simulate", "seed2-ur5", "--config", str(twin), "--out", str(tmp_path / "d"))
    assert code == 2 and "twin of robot 'ur10e'" in err
    rec = synthetic_log(duration=8.0)
    rec.meta["robot"] = "ur10e"
    run = tmp_path / "run.parquet"
    rec.write_parquet(run)
    code, _, err = call("validate-twin", str(run), "--twin", str(twin), "--robot", "ur5")
    assert code == 2 and "not 'ur5'" in err
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"friction": True, "no_such_setting": 1}))
    code, _, err = call("simulate", "replay", "--trajectory-from", str(run), "--config", str(bad))
    assert code == 2 and "no_such_setting" in err
    # a fitted twin's links are checked against its robot when the file is read, and named
    link = [5.0, 0.0, 0.0, 0.1, 0.01, 0.01, 0.01, 0.0, 0.0, 0.0]
    for links, why in (([link] * 4, "links has 4 entries"), ([[-1.0] + link[1:]] + [link] * 5, "mass must be")):
        odd = tmp_path / "odd.json"
        odd.write_text(json.dumps({"kind": "payloadid twin", "robot": "ur10e", "config": {"links": links}}))
        code, _, err = call("simulate", "replay", "--trajectory-from", str(run), "--config", str(odd))
        assert code == 2 and str(odd) in err and why in err and "Traceback" not in err, err
    held = synthetic_log(held=(5,), duration=8.0)
    held.meta["robot"] = "ur10e"
    held.write_parquet(tmp_path / "held.parquet")
    code, _, err = call("fit-twin", "--robot", "ur10e", str(tmp_path / "held.parquet"), "--out", str(tmp_path / "t.json"))
    assert code == 2 and "joint 6" in err and "Traceback" not in err


def test_cli_fit_twin_refuses_logs_of_another_robot(ur10e_data, tmp_path):
    code, _, err = call("fit-twin", "--robot", "ur5", str(ur10e_data / "ur-20_02_06-20sec_5harm.csv"),
                        "--out", str(tmp_path / "t.json"))
    assert code == 2 and "is this a log of ur5" in err


def test_cli_simulate_replay_writes_a_dataset(tmp_path):
    from payloadid.recording.dataset import Dataset

    rec = synthetic_log(duration=6.0)
    rec.meta["robot"] = "ur10e"
    run = tmp_path / "run.parquet"
    rec.write_parquet(run)
    code, out, err = call("simulate", "replay", "--trajectory-from", str(run), "--robot", "ur10e", "--masses", "0,1.5",
                          "--out", str(tmp_path / "ds"), "--workers", "1")
    assert code == 0, err
    assert "position error RMS" in " ".join(out.split())
    ds = Dataset(tmp_path / "ds")
    assert sorted(ds.index["mass"].fillna(0.0)) == [0.0, 1.5]
    sim = ds.load(ds.index["file"].iloc[0])
    assert sim.t[-1] == pytest.approx(rec.t[-1] - rec.t[0], abs=0.05)


def test_simulate_replay_draws_each_runs_centre_of_mass_within_the_spread(tmp_path):
    """sim2real trains on payloads whose COM is not known: with --com-spread each run's COM is
    drawn in a ball around 5 cm out from the flange, on the tool side, the same for a seed."""
    from payloadid.recording.dataset import Dataset

    rec = synthetic_log(duration=4.0)
    rec.meta["robot"] = "ur10e"
    run = tmp_path / "run.parquet"
    rec.write_parquet(run)
    coms = []
    for k in range(2):
        code, _, err = call("simulate", "replay", "--trajectory-from", str(run), "--robot", "ur10e", "--masses",
                            "1,2", "--repetitions", "2", "--com-spread", "0.2", "--out", str(tmp_path / f"ds{k}"),
                            "--workers", "1")
        assert code == 0, err
        idx = Dataset(tmp_path / f"ds{k}").index
        coms.append(idx[["com_x", "com_y", "com_z"]].to_numpy(float))
    c = coms[0]
    assert np.array_equal(c, coms[1])  # from the seed
    assert np.all(np.linalg.norm(c - [0.0, 0.0, 0.05], axis=1) <= 0.2 + 1e-12) and np.all(c[:, 2] >= 0)
    assert len({tuple(x) for x in c}) == 4  # every run its own
    sim = Dataset(tmp_path / "ds0")
    first = sim.load(sim.index["file"].iloc[0])
    assert first.meta["payload"]["com"] == pytest.approx(c[0].tolist())  # the recording carries it
    code, _, err = call("simulate", "replay", "--trajectory-from", str(run), "--robot", "ur10e", "--com-spread", "-1",
                        "--out", str(tmp_path / "bad"))
    assert code == 2 and "--com-spread must be at least 0 m" in err and "Traceback" not in err


@pytest.mark.slow
def test_sim2real_pipeline_at_a_small_size(ur10e_data, tmp_path):
    """Fit the twin on real unloaded runs, run the shared pair's motion on it with known masses,
    train a network on that alone and predict the real loaded run's second half. The twin
    it simulates brakes with the braking ratios it is given (a calibration's)."""
    from payloadid.neural import TrainConfig
    from payloadid.neural.sim2real import sim2real
    from payloadid.recording import read_recording
    from payloadid.recording.dataset import Dataset
    from payloadid.signal import cut

    runs = sorted(p for p in ur10e_data.glob("ur-*.csv") if "Load" not in p.name and "02_19" not in p.name)[:2]
    cfg, _ = fit_twin(SPEC, [read_recording(p) for p in runs], refine=False)
    u = read_recording(ur10e_data / "ur-20_02_19_14harm50sec.csv")
    lo = cut(read_recording(ur10e_data / "ur-20_02_19_14harm50secLoad.csv"), 28.0, None)
    small = TrainConfig(model="ffnn", epochs=3, window=256, hop=64)
    ratios = (1.04, 1.25, 1.1, 1.0, 1.2, 1.05)
    res = sim2real(SPEC, cfg, u, lo, [0.0, 2.5, 5.0], 1, small, workers=1, braking=ratios, folder=tmp_path / "replay")
    sim = Dataset(tmp_path / "replay")
    assert sim.load(sim.index["file"].iloc[0]).meta["twin"]["braking_ratios"] == pytest.approx(list(ratios))
    assert np.isfinite(res["mass_kg"]) and res["mass_std_kg"] > 0
    assert res["signals"] == ["q", "qd", "current"] and res["simulated_runs"] == 3
