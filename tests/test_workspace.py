"""Safe excitation: the floor, a box and self-collision, every link checked; drive figures
for robots from a description; pictures."""

import json

import numpy as np
import pinocchio as pin
import pytest

from payloadid.dynamics import Dynamics
from payloadid.errors import PayloadIDError
from payloadid.excitation import ExcitationConfig, Workspace, check_workspace, design_excitation
from payloadid.excitation.workspace import Capsules, seg_distance
from payloadid.robots import get_robot


def _lowest_link_point(dyn, traj):
    """Lowest joint origin, flange or tool tip over the trajectory at 1 kHz, by Pinocchio's own
    forward kinematics (not the code under test): every point that moves up and down (from
    the elbow on; the base and shoulder only turn about the vertical)."""
    _, q, _, _ = traj.sample(1000.0)
    m, d = dyn.model, dyn.model.createData()
    low = np.inf
    for qk in q[::5]:
        pin.forwardKinematics(m, d, qk)
        pin.updateFramePlacement(m, d, dyn.flange_id)
        zs = [d.oMi[i].translation[2] for i in range(3, m.njoints)] + [d.oMf[dyn.flange_id].translation[2]]
        low = min(low, min(zs))
    return low


@pytest.mark.parametrize("robot", ["ur5", pytest.param("ur10e", marks=pytest.mark.slow)])
def test_the_floor_keeps_every_link_above_the_table(robot):
    dyn = Dynamics(get_robot(robot))
    free = design_excitation(dyn, ExcitationConfig(maxiter=40, workspace=Workspace.none())).trajectory
    safe_ws = Workspace()
    safe = design_excitation(dyn, ExcitationConfig(maxiter=40, workspace=safe_ws)).trajectory
    assert _lowest_link_point(dyn, free) < 0.0  # the unconstrained design goes below the base plane
    assert check_workspace(dyn, free, safe_ws)
    radius = Capsules(dyn, safe_ws).radius
    assert _lowest_link_point(dyn, safe) >= radius + safe_ws.margin - 1e-6
    assert check_workspace(dyn, safe, safe_ws) == []


def test_a_box_is_respected_and_an_impossible_one_refused():
    dyn = Dynamics(get_robot("ur5"))
    box = (-0.6, -0.6, 0.0, 0.6, 0.6, 1.2)
    ws = Workspace(box=box)
    traj = design_excitation(dyn, ExcitationConfig(maxiter=20, workspace=ws)).trajectory
    assert check_workspace(dyn, traj, ws) == []
    pts = Capsules(dyn, ws).points(traj.sample(200.0)[1])
    assert pts[:, 2:, :2].min() > -0.6 and pts[:, 2:, :2].max() < 0.6
    with pytest.raises(PayloadIDError, match="stays in the workspace"):
        design_excitation(dyn, ExcitationConfig(maxiter=2, workspace=Workspace(box=(-0.1, -0.1, 0, 0.1, 0.1, 0.3))))


def test_segment_distance_against_brute_force(rng):
    p1, q1, p2, q2 = (rng.normal(size=(200, 3)) for _ in range(4))
    d = seg_distance(p1, q1, p2, q2)
    s = np.linspace(0, 1, 201)
    a = p1[:, None, :] + (q1 - p1)[:, None, :] * s[None, :, None]
    b = p2[:, None, :] + (q2 - p2)[:, None, :] * s[None, :, None]
    brute = np.linalg.norm(a[:, :, None] - b[:, None, :], axis=-1).min(axis=(1, 2))
    assert np.all(d <= brute + 1e-12) and np.allclose(d, brute, atol=2e-2)


def test_self_collision_is_reported():
    dyn = Dynamics(get_robot("ur5"))
    caps = Capsules(dyn, Workspace(floor=None))
    q = np.array(get_robot("ur5").home, float)[None].repeat(2, 0)
    q[1, 2] = 3.0  # fold the forearm back onto the upper arm
    clear = caps.clearances(q, per_sample=True)["self"]
    assert clear[0].min() > 0 and clear[1].min() < 0


def test_drive_file_replaces_assumed_figures(tmp_path):
    from payloadid.cli import main
    from payloadid.identification.classical import resolve_gains
    from payloadid.robots.loader import resolve_robot, with_drive

    urdf = tmp_path / "arm.xml"  # a robot description (MJCF) with no drive figures
    urdf.write_text(get_robot("ur5").to_mjcf())
    spec = resolve_robot(str(urdf))
    warnings = []
    resolve_gains(spec, None, None, warnings)
    assert "assumed" in warnings[0] and "--drive" in warnings[0]
    drive = tmp_path / "drive.json"
    drive.write_text(json.dumps({"gear_ratio": [101] * 6, "torque_constant": [0.125] * 3 + [0.0922] * 3,
                                 "efficiency": [0.9] * 6, "rated_payload": 5.0}))
    given = with_drive(spec, drive)
    assert np.allclose(given.torque_per_amp(), get_robot("ur5").torque_per_amp())
    warnings = []
    resolve_gains(given, None, None, warnings)
    assert "catalog's nominal" in warnings[0]
    drive.write_text(json.dumps({"gear_ratio": [101] * 5}))
    with pytest.raises(PayloadIDError, match="needs the fields"):
        with_drive(spec, drive)
    with pytest.raises(SystemExit) as e:
        main(["identify", "--robot", str(urdf), "--unloaded", "u", "--loaded", "l", "--drive", str(drive)])
    assert e.value.code == 2


def test_excite_refuses_a_bad_box_and_plots(tmp_path):
    from tests.test_cli_errors import call

    rc, _, err = call("excite", "--box", "1,2,3")
    assert rc == 2 and "expected six numbers" in err
    png = tmp_path / "traj.png"
    rc, out, err = call("excite", "--maxiter", "3", "--duration", "9.6", "--plot", str(png))
    assert rc == 0, err
    assert "limits and workspace at 1 kHz: ok" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_identify_plot(tmp_path):
    from payloadid.identification import TorqueSolution
    from payloadid.plots import plot_identification
    from payloadid.sim import Twin, TwinConfig, payload_link

    spec = get_robot("ur5")
    traj = design_excitation(Dynamics(spec), ExcitationConfig(maxiter=3, duration=9.6)).trajectory
    twin = Twin(spec, TwinConfig.ideal().with_(current_noise=0.02), seed=0)
    est = TorqueSolution(spec).fit(twin.run(traj, payload_link(2.0), run=1), twin.run(traj, None, run=0))
    s = est.samples_
    assert np.allclose(s["torque_difference"] - s["model"], est.fit_.residual)
    path = plot_identification(est, tmp_path / "fit.png")
    assert path.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(PayloadIDError, match="cannot be written"):
        plot_identification(est, tmp_path / "missing" / "fit.png")
