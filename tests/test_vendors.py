import numpy as np
import pytest

from payloadid.errors import PayloadIDError
from payloadid.vendors import R_KUKA, emit, principal_axes, quaternion, zyx_euler_deg


def _rot(axis, deg):
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]), "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def test_urscript_line():
    line = emit("urscript", 2.805, [0.01, -0.02, 0.06], [0.003, 0.004, 0.002, 0.0, 0.0, 0.0])
    assert line == "set_target_payload(2.8050, [0.01000, -0.02000, 0.06000], [0.003000, 0.004000, 0.002000, " \
                   "0.000000, 0.000000, 0.000000])"
    assert emit("urscript", 1.0, [0, 0, 0.05]) == "set_target_payload(1.0000, [0.00000, 0.00000, 0.05000])"


def test_kuka_frame_has_x_out_of_the_flange():
    assert np.allclose(R_KUKA @ [0, 0, 1], [1, 0, 0]) and np.isclose(np.linalg.det(R_KUKA), 1)
    text = emit("kuka", 2.0, [0.0, 0.0, 0.1], [0.002, 0.003, 0.001, 0, 0, 0])
    assert "M 2.0000" in text and "X 100.00" in text and "Y 0.00" in text
    # our Izz (about the tool axis) is KUKA's JX
    assert "J {X 0.001000,Y 0.003000,Z 0.002000}" in text
    assert "A 0.000,B 0.000,C 0.000" in text


def test_principal_axes_and_angles_round_trip():
    r = _rot("z", 20) @ _rot("y", -35) @ _rot("x", 50)
    assert np.allclose(zyx_euler_deg(r), (20, -35, 50))
    inertia = r @ np.diag([0.01, 0.02, 0.03]) @ r.T
    w, v = principal_axes(inertia)
    assert np.allclose(v @ np.diag(w) @ v.T, inertia) and np.isclose(np.linalg.det(v), 1)
    q = quaternion(_rot("z", 90))
    assert np.allclose(q, (np.sqrt(0.5), 0, 0, np.sqrt(0.5)))


def test_abb_loaddata():
    text = emit("abb", 2.805, [0.01, -0.02, 0.06], [0.003, 0.004, 0.002, 0.0, 0.0, 0.0])
    assert text == "PERS loaddata payload:=[2.8050,[10.00,-20.00,60.00],[1.000000,0.000000,0.000000,0.000000]," \
                   "0.003000,0.004000,0.002000];"
    assert "point mass" in emit("abb", 1.0, [0, 0, 0.05])
    with pytest.raises(PayloadIDError, match="unknown --emit"):
        emit("fanuc", 1.0, [0, 0, 0])
