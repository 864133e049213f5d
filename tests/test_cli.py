import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import REPO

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
    (["demo", "--robot", "ur99"], "unknown robot 'ur99'"),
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
    r = run("demo", "--robot", str(p))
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
    assert "payload regressor: condition number" in r.stdout and "rank 10 of 10" in r.stdout
    # the test command's set-up half is the same script; run the suite's quickest file from the clone
    r = subprocess.run(["bash", "-c", "bash scripts/setup.sh && .venv/bin/python -m pytest -q tests/test_robots.py"],
                       cwd=clone, capture_output=True, text=True, env=env, timeout=900)
    assert r.returncode == 0, r.stdout[-2000:]
