import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import REPO
from tests.test_cli_errors import call

EXE = Path(sys.executable).with_name("payloadid")


def run(*args, cwd=None):
    return subprocess.run([str(EXE), *args], capture_output=True, text=True, cwd=cwd, timeout=300)


def test_robots_lists_the_catalog():
    r = run("robots")
    assert r.returncode == 0
    for n in ("ur5", "ur10e", "kuka_kr20", "fanuc_lrmate200id", "yaskawa_gp7", "efort_qh165"):
        assert n in r.stdout


def test_excite_writes_files(tmp_path):
    r = run("excite", "--maxiter", "5", "--csv", str(tmp_path / "t.csv"), "--urscript", str(tmp_path / "t.script"),
            "--save", str(tmp_path / "t.json"))
    assert r.returncode == 0, r.stderr
    assert "condition number" in r.stdout
    assert (tmp_path / "t.script").read_text().startswith("def payloadid_excitation")
    assert json.loads((tmp_path / "t.json").read_text())["robot"] == "ur5"


@pytest.mark.parametrize("args,needle", [
    (["excite", "--robot", "ur99"], "unknown robot 'ur99'"),
    (["excite", "--velocity-scale", "3"], "outside the robot's limits"),
    (["excite", "--robot", "kuka_kr20", "--maxiter", "1", "--urscript", "x.script"], "for Universal Robots arms"),
])
def test_bad_input_is_one_sentence_exit_2(args, needle, tmp_path):
    r = run(*args, cwd=tmp_path)
    assert r.returncode == 2
    assert needle in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_broken_urdf_exit_2(tmp_path):
    p = tmp_path / "arm.urdf"
    p.write_text("<robot name='a'><link")
    r = run("excite", "--robot", str(p))
    assert r.returncode == 2 and "arm.urdf does not load" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_torch_is_the_pinned_build():
    import torch

    assert torch.__version__.startswith("2.13.0")


def _readme_commands():
    lines = (REPO / "README.md").read_text().splitlines()
    cmds = [l.strip() for l in lines if l.strip().startswith("bash scripts/setup.sh")]
    return cmds[:2]


def test_readme_opens_with_two_commands():
    cmds = _readme_commands()
    assert len(cmds) == 2 and "pytest" in cmds[1] and "payloadid" in cmds[0]
    assert (REPO / ".ci" / "run").read_text().count(cmds[1]) == 1


@pytest.mark.slow
def test_readme_main_command_from_a_fresh_clone(tmp_path):
    """The first README command (set-up + main job) in a fresh clone of the committed tree."""
    if not (REPO / ".git").exists():
        pytest.skip("not a git checkout")
    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "-q", str(REPO), str(clone)], check=True)
    if not (clone / "scripts" / "setup.sh").exists():
        pytest.skip("nothing committed yet")
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH")}
    r = subprocess.run(["bash", "-c", _readme_commands()[0]], cwd=clone, capture_output=True, text=True, env=env,
                       timeout=900)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert "RMSE / CRLB" in r.stdout and "set_target_payload(" in r.stdout
    assert (clone / "payloadid-demo" / "report.html").stat().st_size > 10000
    # the test command's set-up half is the same script; run the suite's quickest file from the clone
    r = subprocess.run(["bash", "-c", "bash scripts/setup.sh && .venv/bin/python -m pytest -q tests/test_robots.py"],
                       cwd=clone, capture_output=True, text=True, env=env, timeout=900)
    assert r.returncode == 0, r.stdout[-2000:]


@pytest.fixture(scope="module")
def pair_files(tmp_path_factory):
    """Twin runs on disk: unloaded, 1 kg reference, 2 kg 'unknown', and another trajectory."""
    from payloadid.dynamics import Dynamics
    from payloadid.excitation import ExcitationConfig, design_excitation
    from payloadid.recording import write_rtde_csv
    from payloadid.robots import get_robot
    from payloadid.sim import Twin, TwinConfig, payload_link

    d = tmp_path_factory.mktemp("pair")
    spec = get_robot("ur5")
    traj = design_excitation(Dynamics(spec), ExcitationConfig(maxiter=5)).trajectory
    other = design_excitation(Dynamics(spec), ExcitationConfig(maxiter=5, seed=7)).trajectory
    twin = Twin(spec, TwinConfig.ideal().with_(gain_error=0.04, current_noise=0.02), seed=5)
    twin.run(traj, None, run=0).write_parquet(d / "u.parquet")
    twin.run(traj, payload_link(1.0), run=1).write_parquet(d / "ref.parquet")
    write_rtde_csv(twin.run(traj, payload_link(2.0, (0.0, 0.02, 0.07)), run=2), d / "l.csv")
    twin.run(other, payload_link(2.0), run=3).write_parquet(d / "other.parquet")
    return d


def test_calibrate_then_identify(pair_files, tmp_path):
    d = pair_files
    cal = tmp_path / "cal.json"
    r = run("calibrate", "--robot", "ur5", "--unloaded", str(d / "u.parquet"), "--loaded", str(d / "ref.parquet"),
            "--mass", "1.0", "--out", str(cal))
    assert r.returncode == 0, r.stderr
    c = json.loads(cal.read_text())
    assert c["robot"] == "ur5" and len(c["scales"]) == 6 and c["schema_version"] == 3
    assert len(c["data_sha256"]["loaded"]) == 64
    r = run("identify", "--robot", "ur5", "--unloaded", str(d / "u.parquet"), "--loaded", str(d / "l.csv"),
            "--calibration", str(cal), "--json", "--emit", "urscript")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert abs(out["mass_kg"] - 2.0) < 0.01 and out["mass_std_kg"] > 0
    # the calibration's own uncertainty is part of the reported standard error
    assert len(out["com_m"]) == 3 and abs(out["com_m"][2] - 0.07) < 4 * out["com_std_m"][2] < 0.01
    assert out["method"] == "ts" and out["robot"] == "ur5" and isinstance(out["warnings"], list)
    assert out["inertia_kgm2"] is None or len(out["inertia_kgm2"]) == 6
    assert out["emit"].startswith("set_target_payload(")
    for method in ("gp", "pd"):
        r = run("identify", "--robot", "ur5", "--unloaded", str(d / "u.parquet"), "--loaded", str(d / "l.csv"),
                "--calibration", str(cal), "--method", method, "--emit", "kuka")
        assert r.returncode == 0, r.stderr
        assert "mass" in r.stdout and "LOAD_DATA[1]={M " in r.stdout


def test_identify_bad_input(pair_files, tmp_path):
    d = pair_files
    other_cal = tmp_path / "kr20.json"
    other_cal.write_text(json.dumps({"robot": "kuka_kr20", "scales": [1.0] * 6, "scale_std": [0.0] * 6,
                                     "per_joint": [True] * 6, "common_scale": 1.0, "common_scale_std": 0.0,
                                     "reference_mass": 1.0, "nominal_torque_per_amp": [100.0] * 6}))
    broken_cal = tmp_path / "broken.json"
    broken_cal.write_text(json.dumps({"robot": "ur5", "scales": [1.0] * 5, "scale_std": [0.0] * 6,
                                      "per_joint": [True] * 6, "common_scale": 1.0, "common_scale_std": 0.0,
                                      "reference_mass": 1.0, "nominal_torque_per_amp": [10.0] * 6}))
    cases = [
        (["--unloaded", str(d / "l.csv"), "--loaded", str(d / "u.parquet")], "not heavier than the unloaded"),
        (["--unloaded", str(d / "u.parquet"), "--loaded", str(d / "other.parquet")], "not runs of the same trajectory"),
        (["--unloaded", str(d / "u.parquet"), "--loaded", str(d / "l.csv"), "--calibration", str(other_cal)],
         "made for robot 'kuka_kr20', not 'ur5'"),
        (["--unloaded", str(d / "u.parquet"), "--loaded", str(d / "l.csv"), "--calibration", str(broken_cal)],
         "one entry per joint"),
        (["--unloaded", str(d / "u.parquet"), "--loaded", str(d / "l.csv"), "--method", "xx"], "unknown --method"),
        (["--unloaded", str(d / "u.parquet"), "--loaded", str(d / "missing.csv")], "does not exist"),
        (["--unloaded", str(d / "u.parquet"), "--loaded", str(d / "." / "u.parquet")], "is the --unloaded run itself"),
    ]
    r = run("identify", "--robot", "ur5", *cases[0][0])  # one through the installed command ...
    assert r.returncode == 2 and cases[0][1] in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    for args, needle in cases:  # ... the rest in-process (the same main(), without the start-up)
        code, _, err = call("identify", "--robot", "ur5", *args)
        assert code == 2, (args, err)
        assert needle in err and "Traceback" not in err, err
        assert len(err.strip().splitlines()) == 1
    code, _, err = call("identify", "--robot", "ur10e", "--unloaded", str(d / "u.parquet"), "--loaded", str(d / "l.csv"))
    assert code == 2 and "recorded on robot 'ur5', not 'ur10e'" in err
    for g, needle in (("1,2,x", "comma-separated numbers"), ("1,2,3", "6 positive torques per ampere"),
                      ("1,2,3,4,5,nan", "6 positive torques per ampere"),
                      ("1,2,3,4,5,inf", "6 positive torques per ampere")):
        code, _, err = call("identify", "--robot", "ur5", "--unloaded", str(d / "u.parquet"), "--loaded",
                            str(d / "l.csv"), "--gains", g)
        assert code == 2 and needle in err and "Traceback" not in err, err


def test_identify_with_explicit_gains(pair_files):
    """--gains with the twin's true torque per ampere: no calibration needed, no gain warning."""
    from payloadid.recording import read_recording

    d = pair_files
    true = read_recording(d / "u.parquet").meta["true_torque_per_amp"]
    r = run("identify", "--robot", "ur5", "--unloaded", str(d / "u.parquet"), "--loaded", str(d / "l.csv"),
            "--gains", ",".join(f"{x:.9g}" for x in true), "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert abs(out["mass_kg"] - 2.0) < 4 * out["mass_std_kg"] + 1e-3
    assert not any("nominal value" in w for w in out["warnings"])


def test_calibrate_options_default_to_the_functions():
    """The CLI's calibrate options take calibrate's own defaults (no default copied by hand drifts)."""
    import inspect

    from payloadid.cli import calibrate as cli_calibrate
    from payloadid.identification import calibrate

    fn, cli = inspect.signature(calibrate).parameters, inspect.signature(cli_calibrate).parameters
    for k in ("nuisance", "braking", "per_joint_tol", "inertia"):
        assert str(cli[k].default.default).lower() == str(fn[k].default).lower(), k
