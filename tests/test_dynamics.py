import mujoco
import numpy as np
import pinocchio as pin
import pytest

from payloadid.dynamics import (
    Dynamics, base_parameters, check_physical, from_vector, full_regressor, is_physical, pseudo_inertia,
    random_states, stack, to_vector, transform_matrix,
)
from payloadid.errors import PayloadIDError
from payloadid.robots import Link, get_robot
from tests.test_robots import CATALOG

PAYLOAD = Link("payload", 2.3, (0.012, -0.021, 0.064), (0.0041, 0.0052, 0.0033, 0.0002, -0.0001, 0.0003))


@pytest.mark.parametrize("name", CATALOG)
def test_regressor_times_parameters_is_rnea_minus_armature(name, rng):
    dyn = Dynamics(get_robot(name))
    q, qd, qdd = random_states(dyn, 50, seed=7)
    tau = dyn.rnea(q, qd, qdd)
    pred = np.einsum("nij,j->ni", dyn.regressor(q, qd, qdd), dyn.link_parameters())
    assert np.abs(pred + dyn.armature * qdd - tau).max() < 1e-9
    # and with the armature as regressor columns
    w = full_regressor(dyn, q, qd, qdd, with_armature=True)
    p = np.concatenate([dyn.link_parameters(), dyn.armature])
    assert np.abs(np.einsum("nij,j->ni", w, p) - tau).max() < 1e-9


@pytest.mark.parametrize("name", CATALOG)
def test_payload_regressor_is_the_change_in_rnea(name):
    spec = get_robot(name)
    dyn, loaded = Dynamics(spec), Dynamics(spec, payload=PAYLOAD)
    q, qd, qdd = random_states(dyn, 40, seed=3)
    p = to_vector(PAYLOAD.mass, PAYLOAD.com, PAYLOAD.inertia_matrix())
    delta = loaded.rnea(q, qd, qdd) - dyn.rnea(q, qd, qdd)
    assert np.abs(np.einsum("nij,j->ni", dyn.payload_regressor(q, qd, qdd), p) - delta).max() < 1e-9
    # independent engine: MuJoCo's inverse dynamics of the same MJCF with the payload welded on
    m0 = mujoco.MjModel.from_xml_string(spec.to_mjcf())
    m1 = mujoco.MjModel.from_xml_string(spec.to_mjcf(payload=PAYLOAD))
    d0, d1 = mujoco.MjData(m0), mujoco.MjData(m1)
    for k in range(5):
        for m, d in ((m0, d0), (m1, d1)):
            d.qpos[:], d.qvel[:], d.qacc[:] = q[k], qd[k], qdd[k]
            mujoco.mj_inverse(m, d)
        assert np.allclose(d1.qfrc_inverse - d0.qfrc_inverse, delta[k], atol=1e-8)


@pytest.mark.parametrize("name", CATALOG)
def test_torque_and_payload_regressor_from_one_pass(name):
    """TS takes the loaded run's torque from the regressor it forms anyway."""
    dyn = Dynamics(get_robot(name))
    q, qd, qdd = random_states(dyn, 30, seed=5)
    tau, y = dyn.rnea_and_payload_regressor(q, qd, qdd)
    assert np.abs(tau - dyn.rnea(q, qd, qdd)).max() < 1e-9
    assert np.array_equal(y, dyn.payload_regressor(q, qd, qdd))


def test_payload_regressor_agrees_with_frame_body_regressor():
    dyn = Dynamics(get_robot("ur5"))
    q, qd, qdd = random_states(dyn, 5, seed=11)
    y = dyn.payload_regressor(q, qd, qdd)
    m, d = dyn.model, dyn.data
    for k in range(5):
        pin.rnea(m, d, q[k], qd[k], qdd[k])
        pin.updateFramePlacements(m, d)
        yf = pin.frameBodyRegressor(m, d, dyn.flange_id)  # spatial force at the flange, local
        j = pin.computeFrameJacobian(m, d, q[k], dyn.flange_id, pin.LOCAL)
        assert np.allclose(j.T @ yf, y[k], atol=1e-10)


def test_transform_matrix_matches_pinocchio_se3_action(rng):
    for _ in range(5):
        se3 = pin.SE3.Random()
        inert = pin.Inertia.Random()
        mapped = transform_matrix(se3.rotation, se3.translation) @ inert.toDynamicParameters()
        assert np.allclose(mapped, se3.act(inert).toDynamicParameters(), atol=1e-12)


def random_body(rng):
    """A real rigid body: a cloud of point masses (always physically consistent)."""
    pts, ms = rng.normal(size=(8, 3)) * 0.1 + rng.normal(size=3) * 0.05, rng.uniform(0.1, 1, size=8)
    m = ms.sum()
    c = ms @ pts / m
    r = pts - c
    i_c = sum(mi * (ri @ ri * np.eye(3) - np.outer(ri, ri)) for mi, ri in zip(ms, r))
    return pin.Inertia(m, c, i_c)


def test_conversions_round_trip(rng):
    for _ in range(20):
        inert = random_body(rng)
        p = inert.toDynamicParameters()
        m, c, i_c = from_vector(p)
        assert np.isclose(m, inert.mass) and np.allclose(c, inert.lever) and np.allclose(i_c, inert.inertia)
        assert np.allclose(to_vector(m, c, i_c), p)
        assert is_physical(p)
        assert np.all(np.linalg.eigvalsh(pseudo_inertia(p)) > 0)


def test_nonphysical_parameters_are_rejected():
    p = to_vector(1.0, [0, 0, 0.1], np.diag([0.01, 0.01, 0.01]))
    check_physical(p)
    bad = p.copy()
    bad[4] = -0.5  # Ixx far below what the mass distribution needs
    assert not is_physical(bad)
    with pytest.raises(PayloadIDError, match="not physically consistent"):
        check_physical(bad, "payload")
    with pytest.raises(PayloadIDError, match="not positive"):
        from_vector(np.r_[-1.0, np.zeros(9)])


@pytest.mark.parametrize("name", ["ur5", "kuka_kr20"])
def test_base_parameters_reproduce_the_torques(name):
    dyn = Dynamics(get_robot(name))
    bp = base_parameters(dyn, with_armature=True)
    q, qd, qdd = random_states(dyn, 30, seed=99)  # states not used to find the base
    w = stack(full_regressor(dyn, q, qd, qdd))
    pi = np.concatenate([dyn.link_parameters(), dyn.armature])
    assert np.abs(bp.reduce(w) @ bp.from_standard(pi) - w @ pi).max() < 1e-8
    assert np.linalg.matrix_rank(bp.reduce(w)) == bp.rank < w.shape[1]


def test_friction_regressor_columns():
    dyn = Dynamics(get_robot("ur5"))
    qd = np.array([[0.5, -0.2, 0.0, 1.0, -1.0, 0.3]])
    f = dyn.friction_regressor(qd)[0]
    coef = np.tile([2.0, 3.0, 0.5], 6)  # Coulomb, viscous, offset
    assert np.allclose(f @ coef, 2.0 * np.sign(qd[0]) + 3.0 * qd[0] + 0.5)


def test_wrong_shapes_are_one_sentence():
    dyn = Dynamics(get_robot("ur5"))
    with pytest.raises(PayloadIDError, match=r"qd: expected shape \(N, 6\)"):
        dyn.rnea(np.zeros((3, 6)), np.zeros((3, 5)), np.zeros((3, 6)))
