"""No input reaches a traceback: usage errors exit 2 with typer's usage, bad values one
sentence and exit 2, output paths checked before long work; a property-based fuzz over the
readers and the commands' file and number arguments."""

import contextlib
import io
import json
import math
import string
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from payloadid.cli import main
from payloadid.errors import PayloadIDError
from payloadid.recording import read_recording


def call(*args):
    """Run the CLI in-process: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    code = 0
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            main(list(args))
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else 1
    return code, out.getvalue(), err.getvalue()


@pytest.mark.parametrize("args,code,needle", [
    ([], 2, "Usage: payloadid"),
    (["nosuchcommand"], 2, "No such command"),
    (["demo", "--seed", "abc"], 2, "Invalid value for '--seed'"),
    (["identify"], 2, "Missing option"),
    (["simulate"], 2, "needs a protocol name"),
    (["simulate", "seed2-ur5", "--limit", "-1"], 2, "--limit must be at least 1"),
    (["simulate", "seed2-ur5", "--limit", "0"], 2, "--limit must be at least 1"),
    (["excite", "--rate", "-5"], 2, "--rate must be above 0 Hz"),
    (["excite", "--rate", "0"], 2, "--rate must be above 0 Hz"),
    (["excite", "--harmonics", "0"], 2, "--harmonics must be at least 1"),
    (["excite", "--csv", "/nonexistent/x.csv"], 2, "folder /nonexistent does not exist"),
    (["demo", "--workers", "-1"], 2, "--workers must be at least 0"),
    (["calibrate", "--robot", "ur5", "--unloaded", "a", "--loaded", "b", "--mass", "1", "--out", "/nonexistent/c.json"],
     2, "folder /nonexistent does not exist"),
    (["identify", "--robot", "ur5", "--unloaded", "a", "--loaded", "b", "--cutoff", "0"], 2, "--cutoff must be above"),
    (["identify", "--robot", "ur5", "--unloaded", "a", "--loaded", "b", "--start", "5", "--stop", "2"], 2,
     "--stop (2 s) must be after --start (5 s)"),
    (["identify", "--robot", "ur5", "--unloaded", "a", "--loaded", "b", "--map", "t"], 2, "is not signal=column"),
    (["simulate", "seed2-ur5", "--box", "1,2"], 2, "expected six numbers"),
    (["simulate", "seed2-ur5", "--margin", "-1"], 2, "--margin must be at least 0 m"),
    (["monitor", "--robot", "ur5", "--source", "replay:x.csv", "--unloaded", "u.csv", "--window", "1e9"], 2,
     "--window must be above 0 s and at most 600 s"),
    (["monitor", "--robot", "ur5", "--source", "replay:x.csv", "--unloaded", "u.csv", "--configured", "nan"], 2,
     "--configured must be at least 0 kg, got nan kg"),
    (["monitor", "--robot", "ur5", "--source", "replay:x.csv", "--unloaded", "u.csv", "--k", "inf"], 2,
     "monitor k must be a finite number"),
    (["dashboard", "--robot", "ur5", "--recording", "x.csv", "--unloaded", "u.csv", "--configured", "-1"], 2,
     "--configured must be at least 0 kg"),
    (["serve-tcp", "--replay", "x.csv", "--configured", "inf"], 2, "--configured must be at least 0 kg"),
])
def test_usage_and_value_errors_exit_2_without_traceback(args, code, needle, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, out, err = call(*args)
    assert rc == code, (args, rc, out, err)
    assert needle in out + err, (args, out, err)
    assert "Traceback" not in out + err


@pytest.mark.slow
def test_simulate_takes_a_workspace(tmp_path):
    from payloadid.recording import Dataset

    rc, out, err = call("simulate", "seed2-ur5", "--limit", "1", "--workers", "1", "--box",
                        "-0.7,-0.7,0,0.7,0.7,1.2", "--out", str(tmp_path / "ds"))
    assert rc == 0, err
    assert len(Dataset(tmp_path / "ds")) == 1
    assert "was designed here, not taken from the stored designs" in " ".join(out.split())  # another workspace


def test_simulate_says_nothing_of_a_stored_design(tmp_path):
    rc, out, err = call("simulate", "seed2-ur5", "--limit", "1", "--workers", "1", "--out", str(tmp_path / "ds"))
    assert rc == 0, err
    assert "wrote 1 recordings" in out and "note:" not in out


def test_version_and_protocol_list():
    from payloadid import __version__

    rc, out, _ = call("--version")
    assert rc == 0 and out.strip() == f"payloadid {__version__}"
    rc, out, _ = call("simulate", "--list")
    assert rc == 0 and "seed2-ur5" in out and "stress" in out


def test_help_shows_flags_as_flags():
    rc, out, _ = call("identify", "--help")
    assert rc == 0 and "--json " in out and "<bool>" not in out


def test_an_unexpected_error_is_one_sentence_and_debug_shows_it(monkeypatch):
    import payloadid.cli as cli

    def boom():
        raise RuntimeError("something broke")

    monkeypatch.setattr(cli, "_root", cli._root)  # the callback stays
    monkeypatch.setattr("payloadid.robots.robot_names", boom)
    rc, out, err = call("robots")
    assert rc == 1 and "payloadid robots failed unexpectedly (RuntimeError: something broke)" in err
    assert "--debug" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    with pytest.raises(RuntimeError):
        main(["--debug", "robots"])


def test_inspect_reads_what_users_point_it_at(tmp_path):
    from payloadid.dynamics import Dynamics
    from payloadid.excitation import ExcitationConfig, design_excitation, write_csv
    from payloadid.robots import get_robot
    from payloadid.sim import Twin, TwinConfig

    spec = get_robot("ur5")
    traj = design_excitation(Dynamics(spec), ExcitationConfig(maxiter=2, duration=4.8)).trajectory
    write_csv(tmp_path / "traj.csv", spec, traj, 125.0)
    rc, out, err = call("inspect", str(tmp_path / "traj.csv"))
    assert rc == 0 and "trajectory CSV from payloadid excite" in out, err
    ds = tmp_path / "ds"
    ds.mkdir()
    rec = Twin(spec, TwinConfig.ideal(), seed=0).run(traj, None, run=0)
    rec.write_parquet(ds / "a.parquet")
    from payloadid.recording.dataset import index_row, write_index

    write_index(ds, [index_row("a.parquet", rec)])
    for target in (ds, ds / "index.parquet"):
        rc, out, err = call("inspect", str(target))
        assert rc == 0 and "dataset:" in out and "1 recordings" in out, err
    (tmp_path / "arm.urdf").write_text("<robot name='a'/>")
    rc, _, err = call("inspect", str(tmp_path / "arm.urdf"))
    assert rc == 2 and "is a robot description, not a recording" in err
    one = tmp_path / "one.csv"
    one.write_text(",".join(["0.0"] * 31) + "\n")
    rc, out, err = call("inspect", str(one))
    assert rc != 1 and "Traceback" not in err


def test_identify_batch_out_and_calibration_pair_warning(tmp_path):
    from payloadid.dynamics import Dynamics
    from payloadid.excitation import ExcitationConfig, design_excitation
    from payloadid.robots import get_robot
    from payloadid.sim import Twin, TwinConfig, payload_link

    spec = get_robot("ur5")
    traj = design_excitation(Dynamics(spec), ExcitationConfig(maxiter=3)).trajectory
    twin = Twin(spec, TwinConfig.ideal().with_(current_noise=0.02, gain_error=0.03), seed=2)
    twin.run(traj, None, run=0).write_parquet(tmp_path / "u.parquet")
    twin.run(traj, payload_link(1.0), run=1).write_parquet(tmp_path / "ref.parquet")
    runs = tmp_path / "runs"
    runs.mkdir()
    for k, m in enumerate((0.5, 2.0, 3.0)):
        twin.run(traj, payload_link(m), run=2 + k).write_parquet(runs / f"l{k}.parquet")
    cal = tmp_path / "cal.json"
    rc, _, err = call("calibrate", "--robot", "ur5", "--unloaded", str(tmp_path / "u.parquet"), "--loaded",
                      str(tmp_path / "ref.parquet"), "--mass", "1", "--out", str(cal))
    assert rc == 0, err
    res = tmp_path / "res.jsonl"
    rc, out, err = call("identify", "--robot", "ur5", "--unloaded", str(tmp_path / "u.parquet"), "--loaded", str(runs),
                        "--calibration", str(cal), "--out", str(res), "--json")
    assert rc == 0, err
    rows = [json.loads(x) for x in res.read_text().splitlines()]
    assert [json.loads(x) for x in out.splitlines()] == rows
    assert [round(r["mass_kg"], 1) for r in rows] == [0.5, 2.0, 3.0]
    assert all(r["nuisance"]["chosen"] for r in rows) and all("mass_std_parts_kg" in r for r in rows)
    rc, out, err = call("identify", "--robot", "ur5", "--unloaded", str(tmp_path / "u.parquet"), "--loaded",
                        str(tmp_path / "ref.parquet"), "--calibration", str(cal), "--json")
    assert rc == 0 and "the calibration's own pair" in out
    rc, out, err = call("identify", "--robot", "ur5", "--unloaded", str(tmp_path / "u.parquet"), "--loaded",
                        str(runs / "l1.parquet"), "--calibration", str(cal), "--json", "--start", "1", "--stop", "15")
    assert rc == 0 and abs(json.loads(out)["mass_kg"] - 2.0) < 0.02, err


# ---- fuzz -------------------------------------------------------------------------------

ROW = st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**6, 10**6),
                         st.text(string.printable, max_size=4)), min_size=0, max_size=34)


def _line(values):
    return ",".join(str(v) for v in values)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(ROW, min_size=0, max_size=25), st.sampled_from([None, "ur31", "rtde", "generic"]),
       st.booleans())
def test_readers_raise_only_one_sentence_errors(tmp_path, rows, fmt, header):
    p = tmp_path / "f.csv"
    text = ("timestamp,actual_q_0,actual_qd_0,actual_current_0\n" if header else "") + "\n".join(map(_line, rows))
    p.write_text(text)
    try:
        rec = read_recording(p, format=fmt)
    except PayloadIDError as e:
        msg = str(e)
        assert msg and "\n" not in msg
        return
    assert rec.n_samples >= 1 and np.all(np.diff(rec.t) > 0)
    for v in rec.signals.values():
        assert np.all(np.isfinite(v))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.binary(max_size=300))
def test_readers_on_random_bytes(tmp_path, data):
    p = tmp_path / "g.csv"
    p.write_bytes(data)
    try:
        read_recording(p)
    except PayloadIDError as e:
        assert "\n" not in str(e)


BAD_NUMBERS = st.one_of(st.floats(max_value=0.0, allow_nan=False), st.just(math.nan), st.just(math.inf),
                        st.just(-math.inf), st.text(string.ascii_letters, min_size=1, max_size=5))
NUMBER_OPTIONS = [("excite", "--rate"), ("excite", "--duration"), ("excite", "--span"), ("excite", "--harmonics"),
                  ("excite", "--periods"), ("excite", "--maxiter"), ("demo", "--mass"), ("demo", "--maxiter"),
                  ("simulate seed2-ur5", "--limit"), ("identify", "--cutoff"), ("identify", "--start"),
                  ("calibrate", "--mass")]
PAIR = ["--robot", "ur5", "--unloaded", "u.csv", "--loaded", "l.csv"]


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.sampled_from(NUMBER_OPTIONS), BAD_NUMBERS)
def test_commands_refuse_bad_numbers_without_traceback(tmp_path_factory, option, value):
    cmd, flag = option
    extra = {"identify": PAIR, "calibrate": PAIR + ["--out", "c.json"]}.get(cmd, [])
    if cmd == "calibrate" and flag == "--mass":
        args = [*cmd.split(), *extra, flag, str(value)]
    else:
        args = [*cmd.split(), *extra, *(["--mass", "1"] if cmd == "calibrate" else []), flag, str(value)]
    rc, out, err = call(*args)
    assert rc == 2, (args, rc, err)
    assert "Traceback" not in out + err


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(ROW, min_size=1, max_size=12), st.sampled_from(["identify", "calibrate", "inspect"]))
def test_commands_on_broken_files_exit_2(tmp_path_factory, rows, cmd):
    d = tmp_path_factory.mktemp("fz")
    f, g = d / "bad.csv", d / "bad2.csv"  # two names: one file for both runs is refused before it is read
    f.write_text("\n".join(map(_line, rows)))
    g.write_text(f.read_text())
    args = {"identify": ["identify", "--robot", "ur5", "--unloaded", str(f), "--loaded", str(g)],
            "calibrate": ["calibrate", "--robot", "ur5", "--unloaded", str(f), "--loaded", str(g), "--mass", "1",
                          "--out", str(d / "c.json")],
            "inspect": ["inspect", str(f)]}[cmd]
    rc, out, err = call(*args)
    assert rc in (0, 2), (rc, err)
    assert "Traceback" not in out + err


def test_cli_defaults_are_the_configs_defaults():
    """No default copied by hand and drifted: the CLI's options against the dataclasses."""
    import typer

    from payloadid.cli import app
    from payloadid.excitation import ExcitationConfig, Workspace
    from payloadid.signal import SignalConfig

    cmds = typer.main.get_command(app).commands
    defaults = {name: {p.name: p.default for p in c.params} for name, c in cmds.items()}
    ws, sig, ex = Workspace(), SignalConfig(), ExcitationConfig()
    for cmd in ("excite", "simulate"):
        assert defaults[cmd]["floor"] == ws.floor and defaults[cmd]["margin"] == ws.margin
        assert defaults[cmd]["self_collision"] == ws.self_collision
    for cmd in ("calibrate", "identify"):
        d = defaults[cmd]
        assert (d["filter"], d["cutoff"], d["trim"]) == (sig.filter, sig.cutoff, sig.trim)
    e = defaults["excite"]
    for k in ("harmonics", "duration", "periods", "span", "velocity_scale", "seed", "criterion", "maxiter",
              "reciprocating"):
        assert e[k] == getattr(ex, k), k


@pytest.mark.parametrize("n", [1, 2])
def test_a_run_of_one_or_two_samples_is_one_sentence_without_numpy_warnings(tmp_path, n):
    from payloadid.recording import Recording

    t = np.arange(n) * 0.008
    rec = Recording(t, {"q": np.zeros((n, 6)), "qd": np.zeros((n, 6)), "current": np.zeros((n, 6))},
                    {"robot": "ur10e", "source": "short"})
    f, g = tmp_path / "short.parquet", tmp_path / "short2.parquet"
    rec.write_parquet(f)
    rec.write_parquet(g)
    twin = tmp_path / "twin.json"
    twin.write_text(json.dumps({"kind": "payloadid twin", "robot": "ur10e", "config": {}}))
    pair = ["--robot", "ur10e", "--unloaded", str(f), "--loaded", str(g)]
    for args in (["identify", *pair], ["identify", *pair, "--method", "pd"],
                 ["calibrate", *pair, "--mass", "1", "--out", str(tmp_path / "c.json")],
                 ["fit-twin", "--robot", "ur10e", str(f), "--out", str(tmp_path / "t.json")],
                 ["validate-twin", "--twin", str(twin), str(f)]):
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)  # a mean of nothing must not reach the user
            rc, out, err = call(*args)
        assert rc == 2, (args, out, err)
        assert "sample(s): too few for a run" in err and "Traceback" not in err, (args, err)


@pytest.mark.parametrize("settings_,needle", [
    ({"pd_integral": "x"}, "twin setting pd_integral must be a finite number, got 'x'"),
    ({"stick": 1}, "twin setting stick must be true or false, got 1"),
    ({"coulomb_nm": [1, "a", 3, 4, 5, 6]}, "twin setting coulomb_nm must be a list of numbers or null"),
    ({"log_decimals": 4.5}, "twin setting log_decimals must be a whole number or null, got 4.5"),
    ({"gain_distribution": 3}, "twin setting gain_distribution must be a name, got 3"),
])
def test_a_twin_file_with_a_value_of_the_wrong_kind_names_the_setting(tmp_path, settings_, needle):
    twin = tmp_path / "twin.json"
    twin.write_text(json.dumps({"kind": "payloadid twin", "robot": "ur10e", "config": settings_}))
    rc, out, err = call("simulate", "seed2-ur5", "--out", str(tmp_path / "ds"), "--config", str(twin))
    assert rc == 2 and needle in err and "Traceback" not in err, err
