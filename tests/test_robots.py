import math

import mujoco
import numpy as np
import pytest

from payloadid.dynamics import Dynamics
from payloadid.errors import PayloadIDError
from payloadid.robots import Joint, Link, get_robot, robot_names, spec_from_file

CATALOG = ["ur5", "ur10e", "kuka_kr20", "fanuc_lrmate200id", "yaskawa_gp7", "efort_qh165"]


def test_catalog_has_the_issue_robots():
    assert set(CATALOG) <= set(robot_names())


@pytest.mark.parametrize("name", CATALOG)
def test_spec_is_complete_and_loads_in_both_engines(name):
    s = get_robot(name)
    assert s.dof == 6 and s.rated_payload > 0 and s.sources
    lim = s.limits()
    assert np.all(lim["lower"] < lim["upper"]) and np.all(lim["velocity"] > 0)
    assert np.all(s.torque_per_amp() > 0)
    m = mujoco.MjModel.from_xml_string(s.to_mjcf())
    assert m.nv == 6 and m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "flange") >= 0
    dyn = Dynamics(s)
    # the MJCF keeps limits in radians and the armature
    assert np.allclose(dyn.model.lowerPositionLimit, lim["lower"])
    assert np.allclose(dyn.armature, [j.armature for j in s.joints])
    assert np.allclose(m.body_mass[1:], [l.mass for l in s.links])


def test_ur5_kinematics_match_the_published_dh_table():
    dyn = Dynamics(get_robot("ur5"))
    # UR5 at zero: x = a2 + a3, y = -(d4 + d6), z = d1 - d5
    assert np.allclose(dyn.flange_pose(np.zeros(6)).translation, [-0.81725, -0.19145, 0.089159 - 0.09465], atol=1e-9)


def test_ur10e_spec_matches_the_description_shipped_with_the_data(ur10e_data, rng):
    shipped = Dynamics(spec_from_file(ur10e_data / "ur10e.urdf"))
    ours = Dynamics(get_robot("ur10e"))
    q, qd, qdd = rng.normal(size=(3, 20, 6))
    a = shipped.rnea(q, qd, qdd) - shipped.armature * qdd
    b = ours.rnea(q, qd, qdd) - ours.armature * qdd
    assert np.abs(a - b).max() < 1e-8  # the shipped file rounds pi/2 to 11 digits
    assert np.allclose(shipped.flange_pose(q[0]).homogeneous, ours.flange_pose(q[0]).homogeneous, atol=1e-10)


def test_unknown_robot_is_one_sentence():
    with pytest.raises(PayloadIDError, match="unknown robot 'ur99'; known robots: ur5"):
        get_robot("ur99")


def test_nonphysical_link_is_rejected():
    with pytest.raises(PayloadIDError, match="triangle inequality"):
        Link("bad", 1.0, (0, 0, 0), (1.0, 1.0, 3.0, 0, 0, 0))
    with pytest.raises(PayloadIDError, match="mass must be a positive"):
        Link("bad", -1.0, (0, 0, 0), (1.0, 1.0, 1.0, 0, 0, 0))


def test_bad_joint_is_rejected():
    with pytest.raises(PayloadIDError, match="efficiency"):
        Joint("j", (0, 0, 0), (0, 0, 0), -1, 1, 1, 1, 1, efficiency=1.5)
    with pytest.raises(PayloadIDError, match="lower limit"):
        Joint("j", (0, 0, 0), (0, 0, 0), 1, -1, 1, 1, 1)


def test_broken_urdf_is_one_sentence(tmp_path):
    p = tmp_path / "broken.urdf"
    p.write_text("<robot name='x'><link name='a'>")
    with pytest.raises(PayloadIDError, match=r"broken.urdf does not load"):
        spec_from_file(p)
    with pytest.raises(PayloadIDError, match="does not exist"):
        spec_from_file(tmp_path / "missing.urdf")
    empty = tmp_path / "empty.xml"
    empty.write_text("<mujoco/>")
    with pytest.raises(PayloadIDError) as e:  # Pinocchio's message, not where in its C++ it was thrown
        spec_from_file(empty)
    assert str(e.value) == f"robot description {empty} does not load: MJCF parser: no body found in parsed tree."


def test_drive_gain_formula():
    j = get_robot("efort_qh165").joints[0]
    assert math.isclose(j.torque_per_amp, j.torque_constant * 210 * 0.8)
