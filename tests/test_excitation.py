import re

import numpy as np
import pytest

from payloadid.dynamics import Dynamics, base_parameters, full_regressor, stack
from payloadid.errors import PayloadIDError
from payloadid.excitation import (
    ExcitationConfig, FourierTrajectory, check_limits, design_excitation, initial_guess, urscript, write_csv,
)
from payloadid.robots import get_robot


@pytest.fixture(scope="module")
def ur5_design():
    dyn = Dynamics(get_robot("ur5"))
    return dyn, design_excitation(dyn, ExcitationConfig(maxiter=30))


def test_derivatives_are_analytic(rng):
    traj = FourierTrajectory(rng.normal(size=6), rng.normal(size=(6, 5)) * 0.1, rng.normal(size=(6, 5)) * 0.1, 9.6, 19.2)
    t = np.linspace(0.1, 9, 50)
    h = 1e-5
    q_p, qd_p, _ = traj.evaluate(t + h)
    q_m, qd_m, _ = traj.evaluate(t - h)
    _, qd, qdd = traj.evaluate(t)
    assert np.allclose((q_p - q_m) / (2 * h), qd, atol=1e-7)
    assert np.allclose((qd_p - qd_m) / (2 * h), qdd, atol=1e-6)


def test_optimised_trajectory_is_better_and_within_limits(ur5_design):
    dyn, res = ur5_design
    print(f"UR5 payload regressor condition number: initial {res.cond_initial:.2f}, optimised {res.cond:.2f}")
    assert res.cond * 5 <= res.cond_initial
    assert check_limits(dyn.spec, res.trajectory, rate=1000.0) == []
    # zero velocity and acceleration at start and end
    _, qd, qdd = res.trajectory.evaluate([0.0, res.trajectory.duration])
    assert np.abs(qd).max() < 1e-9 and np.abs(qdd).max() < 1e-9
    # the excursion honours the span around the home pose
    _, q, _, _ = res.trajectory.sample(1000.0)
    assert np.abs(q - np.array(dyn.spec.home)).max() <= 1.2 + 1e-9


def test_base_regressor_has_full_rank_on_the_optimised_trajectory(ur5_design):
    dyn, res = ur5_design
    bp = base_parameters(dyn, with_armature=True)
    _, q, qd, qdd = res.trajectory.sample(dyn.spec.sample_rate)
    w = bp.reduce(stack(full_regressor(dyn, q, qd, qdd)))
    assert np.linalg.matrix_rank(w) == bp.rank == w.shape[1]


def test_same_seed_same_trajectory_and_different_seed_differs():
    dyn = Dynamics(get_robot("ur5"))
    cfg = ExcitationConfig(maxiter=5)
    a = design_excitation(dyn, cfg).trajectory
    b = design_excitation(dyn, cfg).trajectory
    c = design_excitation(dyn, ExcitationConfig(maxiter=5, seed=1)).trajectory
    assert np.array_equal(a.a, b.a) and np.array_equal(a.b, b.b) and np.array_equal(a.q0, b.q0)
    assert not np.allclose(a.a, c.a)


def test_every_protocol_design_is_stored_and_holds_its_limits():
    """The store must hold each design the protocols use, as the search made it here: a new
    robot model, protocol or search version needs `scripts/store_designs.py` run again."""
    from payloadid.excitation.design import design_key, stored_design
    from payloadid.sim.protocols import stored_design_configs

    dyns = {}
    for robot, cfg in stored_design_configs():
        dyn = dyns.setdefault(robot, Dynamics(get_robot(robot)))
        entry = stored_design(dyn, cfg)
        assert entry is not None, f"no stored design {design_key(dyn, cfg)} for {robot}: run scripts/store_designs.py"
        assert entry["robot"] == robot and entry["config"] == repr(cfg)
        res = design_excitation(dyn, cfg)
        assert check_limits(dyn.spec, res.trajectory, rate=1000.0) == []
        assert res.cond == pytest.approx(entry["cond"], rel=1e-9)  # the same regressor it was made on
        assert res.cond < res.cond_initial  # the search improved on its start (see FALLBACK_CANDIDATES)


def test_a_stored_design_is_not_searched_again(monkeypatch):
    """The search turns a change of 1e-13 in its objective into another design (another CPU's
    arithmetic is such a change); a stored design is handed back as stored."""
    import payloadid.excitation.design as design
    from payloadid.sim.protocols import design_config

    dyn, cfg = Dynamics(get_robot("ur5")), design_config(19.2)
    entry = design.stored_design(dyn, cfg)
    cond = design._Problem.cond
    monkeypatch.setattr(design._Problem, "cond", lambda self, traj: cond(self, traj) * (1 + 1e-13))
    monkeypatch.setattr(design.scipy.optimize, "minimize", None)  # a search would fail
    res = design_excitation(dyn, cfg)
    assert np.array_equal(res.trajectory.a, entry["a"]) and np.array_equal(res.trajectory.b, entry["b"])
    assert np.array_equal(res.trajectory.q0, entry["q0"]) and res.iterations == entry["iterations"]
    with pytest.raises(TypeError):  # stored=False searches
        design_excitation(dyn, cfg, stored=False)


def test_base_criterion_runs_and_respects_limits():
    dyn = Dynamics(get_robot("fanuc_lrmate200id"))
    res = design_excitation(dyn, ExcitationConfig(criterion="base", maxiter=3, grid=60))
    assert check_limits(dyn.spec, res.trajectory) == []
    assert res.cond <= res.cond_initial


def test_reciprocating_design_retraces_its_path_and_starts_at_rest():
    dyn = Dynamics(get_robot("ur5"))
    res = design_excitation(dyn, ExcitationConfig(reciprocating=True, maxiter=20, grid=60))
    tr = res.trajectory
    assert np.all(tr.a == 0)
    t = np.linspace(0, tr.period, 97)
    q, qd, _ = tr.evaluate(t)
    q_back, qd_back, _ = tr.evaluate(tr.period - t)
    assert np.allclose(q, q_back, atol=1e-12) and np.allclose(qd, -qd_back, atol=1e-12)
    _, qd0, qdd0 = tr.evaluate([0.0, tr.period / 2])
    assert np.allclose(qd0, 0, atol=1e-12) and np.allclose(qdd0[0], 0, atol=1e-9)  # at rest at the start
    assert check_limits(dyn.spec, tr) == [] and res.cond <= res.cond_initial


@pytest.mark.parametrize("kw,match", [
    ({"velocity_scale": 1.5}, "outside the robot's limits"),
    ({"harmonics": 1}, "harmonics must be at least 2"),
    ({"center": (9.0, 0, 0, 0, 0, 0)}, "outside the position limits of shoulder_pan_joint"),
])
def test_requests_outside_limits_are_one_sentence(kw, match):
    with pytest.raises(PayloadIDError, match=match):
        initial_guess(Dynamics(get_robot("ur5")), ExcitationConfig(**kw))


def test_check_limits_names_the_joint():
    spec = get_robot("ur5")
    traj = FourierTrajectory(np.zeros(6), np.zeros((6, 5)), np.zeros((6, 5)), 10.0, 10.0)
    fast = FourierTrajectory(np.zeros(6), np.full((6, 5), 2.0), np.zeros((6, 5)), 1.0, 1.0)
    assert check_limits(spec, traj) == []
    msgs = check_limits(spec, fast)
    assert any("shoulder_pan_joint exceeds its velocity limit" in m for m in msgs)


URSCRIPT_CALLS = {"def", "textmsg", "movej", "servoj", "sin", "cos", "stopj", "payloadid_excitation"}


def test_urscript_is_valid_text_naming_only_the_robot(ur5_design):
    dyn, res = ur5_design
    spec = dyn.spec
    lim = spec.limits()
    for mode in ("servoj", "movej"):
        text = urscript(spec, res.trajectory, mode)
        assert text.isascii() and text.startswith("def payloadid_excitation():")
        code = [l.split("#")[0] for l in text.splitlines()]
        # blocks balance: one 'end' per def / while
        opens = sum(1 for l in code if re.match(r"\s*(def |while )", l))
        assert opens == sum(1 for l in code if l.strip() == "end")
        calls = set(re.findall(r"([A-Za-z_]\w*)\(", "\n".join(code)))
        assert calls <= URSCRIPT_CALLS, calls - URSCRIPT_CALLS
        comments = "\n".join(l for l in text.splitlines() if l.strip().startswith("#"))
        names = set(re.findall(r"\b\w+_joint\b", comments))
        assert names == set(spec.joint_names)
        for v in lim["velocity"]:
            assert f"{v:.4g}" in comments
        # every 6-vector pose commanded lies within the position limits
        for vec in re.findall(r"movej\(\[([^\]]*)\]", text):
            q = np.array([float(x) for x in vec.split(",")])
            assert q.shape == (6,) and np.all(q >= lim["lower"]) and np.all(q <= lim["upper"])
        assert "servoj" in text if mode == "servoj" else "servoj" not in text
    # the servoj program's series, evaluated as URScript would, gives the designed trajectory
    text = urscript(spec, res.trajectory, "servoj")
    t = 3.21
    env = {"sin": np.sin, "cos": np.cos, "t": t}
    exprs = re.findall(r"^\s*q\d = (.*)$", text, flags=re.M)
    q = [eval(e, {"__builtins__": {}}, env) for e in exprs]
    assert np.allclose(q, res.trajectory.evaluate(t)[0][0], atol=1e-7)


def test_urscript_only_for_ur():
    traj = FourierTrajectory(np.zeros(6), np.zeros((6, 5)), np.zeros((6, 5)), 10.0, 10.0)
    with pytest.raises(PayloadIDError, match="for Universal Robots arms"):
        urscript(get_robot("kuka_kr20"), traj)


def test_csv_export(tmp_path, ur5_design):
    dyn, res = ur5_design
    p = tmp_path / "traj.csv"
    write_csv(p, dyn.spec, res.trajectory, 125.0)
    header = p.read_text().splitlines()[0].split(",")
    assert header[0] == "t" and header[1] == "q_shoulder_pan_joint" and len(header) == 19
    data = np.loadtxt(p, delimiter=",", skiprows=1)
    assert data.shape == (2400, 19)
    assert np.allclose(data[:, 1:7], res.trajectory.evaluate(data[:, 0])[0], atol=1e-7)
