import numpy as np
import pytest

from payloadid.dynamics import Dynamics, to_vector
from payloadid.excitation import ExcitationConfig, design_excitation
from payloadid.robots import get_robot
from payloadid.sim import PROTOCOLS, Twin, TwinConfig, payload_link, protocol_runs, simulate

PAYLOAD = payload_link(2.0, com=(0.01, -0.02, 0.06))


@pytest.fixture(scope="module")
def ur5_traj():
    spec = get_robot("ur5")
    traj = design_excitation(Dynamics(spec), ExcitationConfig(maxiter=10)).trajectory
    return spec, traj


def joint_torque(twin, rec):
    return rec["current"] * twin.kt_true * twin.eta_motoring


def test_ideal_twin_equals_pinocchio_with_the_true_parameters(ur5_traj):
    spec, traj = ur5_traj
    twin = Twin(spec, TwinConfig.ideal().with_(perturbation=0.05), seed=4)  # true robot differs from nominal
    rec = twin.run(traj, PAYLOAD)
    assert np.array_equal(rec["q"], rec["q_target"])
    truth = Dynamics(twin.true_spec, payload=PAYLOAD)  # the true parameters handed to Pinocchio
    tau = truth.rnea(rec["q"], rec["qd"], rec["qdd_target"])
    assert np.abs(joint_torque(twin, rec) - tau).max() < 1e-8
    nominal = Dynamics(spec).rnea(rec["q"], rec["qd"], rec["qdd_target"])
    assert np.abs(rec["torque_target"] - nominal).max() < 1e-8  # controller's model: nominal, no payload
    assert np.abs(joint_torque(twin, rec) - nominal).max() > 1.0  # the payload and perturbation show


def test_default_effects_move_torques_by_their_budget(ur5_traj):
    spec, traj = ur5_traj
    cfg = TwinConfig()
    twin = Twin(spec, cfg, seed=4)
    rec = twin.run(traj, PAYLOAD)
    truth = Dynamics(twin.true_spec, payload=PAYLOAD)
    # tracking error exists but stays small
    err = np.abs(rec["q"] - rec["q_target"]).max()
    assert 1e-4 < err < 0.1
    # residual against rigid-body torques at the actual state is friction + noise + drive
    qdd = np.gradient(rec["qd"], rec.t, axis=0)
    resid = rec["control_current"] * twin.kt_true * twin.eta_motoring - truth.rnea(rec["q"], rec["qd"], qdd)
    rated = spec.limits()["effort"]
    fric_scale = rated * (cfg.coulomb + cfg.stribeck)
    rms = np.sqrt((resid**2).mean(0))
    assert np.all(rms > 0.3 * fric_scale) and np.all(rms < 5 * fric_scale + 0.1 * rated)
    # the measured current differs from the commanded by the sensor noise (std 0.02 A, 1 mA steps)
    noise = rec["current"] - rec["control_current"]
    assert abs(noise.std() - cfg.current_noise) < 0.1 * cfg.current_noise
    # dropped samples and jitter
    assert rec.n_samples < int(round(traj.duration * spec.sample_rate))
    assert np.all(np.diff(rec.t) > 0)


def test_payload_changes_currents_as_the_payload_regressor_predicts(ur5_traj):
    spec, traj = ur5_traj
    cfg = TwinConfig.ideal().with_(perturbation=0.03, current_noise=0.02)
    twin = Twin(spec, cfg, seed=2)
    a, b = twin.run(traj, None, run=0), twin.run(traj, PAYLOAD, run=1)
    k_true = twin.kt_true * twin.eta_motoring  # ideal drive: one efficiency both ways
    dtau = (b["current"] - a["current"]) * k_true
    y = Dynamics(spec).payload_regressor(a["q_target"], a["qd_target"], a["qdd_target"])
    pred = np.einsum("nij,j->ni", y, to_vector(PAYLOAD.mass, PAYLOAD.com, PAYLOAD.inertia_matrix()))
    resid = dtau - pred
    budget = np.sqrt(2) * cfg.current_noise * k_true  # two noisy currents
    assert np.all(resid.std(0) < 1.3 * budget)
    # and with every default effect on, the prediction still explains most of the change
    twin = Twin(spec, TwinConfig(), seed=2)
    a, b = twin.run(traj, None, run=0), twin.run(traj, PAYLOAD, run=0)
    ia, ib = np.interp(b.t, a.t, a["current"][:, 1]), b["current"][:, 1]
    yb = Dynamics(spec).payload_regressor(b["q_target"], b["qd_target"], b["qdd_target"])[:, 1]
    pb = yb @ to_vector(PAYLOAD.mass, PAYLOAD.com, PAYLOAD.inertia_matrix())
    assert np.corrcoef((ib - ia) * twin.k_nominal[1], pb)[0, 1] > 0.9


def test_same_seed_gives_byte_identical_recordings(ur5_traj, tmp_path):
    spec, traj = ur5_traj
    files = []
    for k, seed in enumerate([7, 7, 8]):
        rec = Twin(spec, TwinConfig(), seed=seed).run(traj, PAYLOAD, run=1)
        files.append(tmp_path / f"{k}.parquet")
        rec.write_parquet(files[-1])
    assert files[0].read_bytes() == files[1].read_bytes()
    assert files[0].read_bytes() != files[2].read_bytes()


def test_protocol_sizes():
    assert len(protocol_runs(PROTOCOLS["seed2-ur5"], full=True)) == 9 * 50
    assert len(protocol_runs(PROTOCOLS["seed2-ur5-unseen"])) == 81
    multi = protocol_runs(PROTOCOLS["seed1-multirobot"])
    assert {r["robot"] for r in multi} == {"kuka_kr20", "fanuc_lrmate200id", "yaskawa_gp7"}
    assert max(r["mass"] for r in multi if r["robot"] == "kuka_kr20") == 20.0


def test_simulate_writes_a_dataset(tmp_path):
    from payloadid.recording import Dataset

    rows = simulate(PROTOCOLS["seed2-ur5"], tmp_path, seed=1, limit=3, workers=2, design_maxiter=5)
    ds = Dataset(tmp_path)
    assert len(ds) == 3 == len(rows) and ds.meta["protocol"] == "seed2-ur5"
    rec = ds.load(ds.index.file[0])
    assert rec.meta["robot"] == "ur5" and rec.missing == []
    # the index says where each excitation came from: 5 iterations are no stored design
    (e,) = ds.meta["excitations"]
    assert e["robot"] == "ur5" and e["stored"] is False and not e["reciprocating"]
    simulate(PROTOCOLS["seed2-ur5"], tmp_path / "stored", seed=0, limit=1, workers=1)
    assert [x["stored"] for x in Dataset(tmp_path / "stored").meta["excitations"]] == [True]


def test_a_lockstep_batch_equals_single_runs(ur5_traj):
    spec, traj = ur5_traj
    twin = Twin(spec, TwinConfig(), seed=3)
    payloads = [None, PAYLOAD, payload_link(3.0)]
    batch = twin.run_batch(traj, payloads, [0, 1, 2])
    for r, p in enumerate(payloads):
        single = twin.run(traj, p, run=r)
        assert single.equals(batch[r], atol=1e-9)


@pytest.mark.slow
def test_seed1_dynamic_scenarios(tmp_path):
    from payloadid.excitation import FourierTrajectory
    from payloadid.recording import Dataset
    from payloadid.sim import flange_acceleration

    proto = PROTOCOLS["seed1-dynamic"]
    runs = protocol_runs(proto)
    assert len(runs) == 3 * 5 * 2 and len(protocol_runs(proto, full=True)) == 3 * 5 * 10
    assert [s.name for s in proto.scenarios] == ["picking", "welding", "polishing"]
    simulate(proto, tmp_path, seed=2, workers=2)
    ds = Dataset(tmp_path)
    spec = get_robot("kuka_kr20")
    peaks = {}
    for f in ds.index.file:
        rec = ds.load(f)
        s = rec.meta["scenario_settings"]
        peak = flange_acceleration(spec, FourierTrajectory.from_dict(rec.meta["trajectory"])).max() / 9.81
        assert peak == pytest.approx(s["peak_accel_g"], rel=2e-3)
        peaks.setdefault(s["name"], set()).add(round(peak, 2))
        tr = FourierTrajectory.from_dict(rec.meta["trajectory"])
        t = np.linspace(0, tr.period, 50)
        back = np.allclose(tr.evaluate(t)[0], tr.evaluate(tr.period - t)[0], atol=1e-12)
        assert back == (s["name"] == "polishing") == s["reciprocating"]  # the stroke retraces its path
        if s["name"] == "picking" and rec.meta["payload"]:
            com = rec.meta["payload"]["com"]
            assert max(abs(com[0]), abs(com[1])) <= 0.03 and (com[0], com[1]) != (0.0, 0.0)
        if s["name"] != "picking" and rec.meta["payload"]:
            assert rec.meta["payload"]["com"][:2] == [0.0, 0.0]
    assert peaks["picking"] == {0.5} and peaks["polishing"] == {0.4}
    assert len(peaks["welding"]) == 2 and all(0.3 <= p <= 0.6 for p in peaks["welding"])


def test_contact_force_reaches_the_joints_through_the_flange_jacobian(ur5_traj):
    import pinocchio as pin

    from payloadid.sim.scenarios import contact_force

    spec, traj = ur5_traj
    cfg = TwinConfig.ideal().with_(perfect_tracking=False)
    twin = Twin(spec, cfg, seed=0)
    push = contact_force(2.0, 0.0, np.pi / 2)  # constant: 2 kg-weight pressing down on the flange
    free, pressed = twin.run(traj, None, run=0), twin.run(traj, None, run=0, flange_force=push)
    dyn = Dynamics(spec)
    q = pressed["q"][::25]
    expect = np.empty_like(q)
    for k, qk in enumerate(q):
        jac = pin.computeFrameJacobian(dyn.model, dyn.data, qk, dyn.flange_id, pin.LOCAL_WORLD_ALIGNED)[:3]
        expect[k] = -jac.T @ push(0.0)  # the motors hold against the push
    k_true = twin.kt_true * twin.eta_motoring
    got = ((pressed["control_current"] - free["control_current"]) * k_true)[::25]
    got, expect = got[5:], expect[5:]  # the first second: the controller settles against the push
    assert np.abs(got - expect).max() < 0.05 * np.abs(expect).max()


def test_joint_elasticity_winds_the_gears_up_by_torque_over_stiffness():
    from payloadid.excitation import FourierTrajectory
    from payloadid.errors import PayloadIDError

    spec = get_robot("kuka_kr20")
    q0 = np.array(spec.home) + np.array([0, 0.3, -0.2, 0, 0.4, 0])
    hold = FourierTrajectory(q0, np.zeros((6, 1)), np.zeros((6, 1)), 3.0, 3.0)  # a static pose
    cfg = TwinConfig.ideal().with_(perfect_tracking=False, control_rate=1000)
    rigid = Twin(spec, cfg, seed=0).run(hold, payload_link(10.0), run=0)
    twin = Twin(spec, cfg.with_(elasticity=True), seed=0)
    elastic = twin.run(hold, payload_link(10.0), run=0)
    # the drives hold the motors where the rigid arm's joints are; the links sag by tau / K
    tau = elastic["current"][-1, :3] * twin.kt_true[:3] * twin.eta_motoring[:3]
    sag = (elastic["q"] - rigid["q"])[-1, :3]
    assert np.abs(tau[1:]).min() > 100  # shoulder and elbow carry the arm
    assert np.allclose(sag, -tau / twin.k_spring, rtol=0.02, atol=1e-7)
    # and the payload is still identified through the springs
    from payloadid.identification import TorqueSolution

    traj = design_excitation(Dynamics(spec), ExcitationConfig(maxiter=5)).trajectory
    u, lo = twin.run(traj, None, run=0), twin.run(traj, payload_link(5.0), run=1)
    assert TorqueSolution(spec).fit(lo, u).mass_ == pytest.approx(5.0, rel=0.01)
    with pytest.raises(PayloadIDError, match="raise the twin's control_rate"):
        Twin(get_robot("ur5"), TwinConfig(elasticity=True), seed=0)  # rotor too light for 500 Hz


@pytest.mark.slow
def test_a_dataset_does_not_depend_on_the_core_count(tmp_path):
    a, b = tmp_path / "one", tmp_path / "two"
    simulate(PROTOCOLS["seed2-ur5"], a, seed=4, limit=10, workers=1)
    simulate(PROTOCOLS["seed2-ur5"], b, seed=4, limit=10, workers=2)
    files = sorted(p.name for p in a.iterdir())
    assert len(files) == 11 and files == sorted(p.name for p in b.iterdir())
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f
