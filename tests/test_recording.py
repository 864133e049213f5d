
import numpy as np
import pytest

from payloadid.errors import PayloadIDError
from payloadid.recording import SIGNALS, Dataset, Recording, index_row, read_recording, write_index, write_rtde_csv
from tests.test_cli import run


def make_rec(rng, n=50):
    t = np.arange(n) * 0.008
    sig = {s: rng.normal(size=(n, 6)) for s in SIGNALS}
    return Recording(t, sig, {"robot": "ur5", "sample_rate": 125.0, "payload": {"mass": 1.5, "com": [0, 0, 0.05]},
                              "scenario": "test", "seed": 3})


@pytest.mark.parametrize("delim", [" ", ","])
def test_rtde_csv_round_trip(tmp_path, rng, delim):
    rec = make_rec(rng)
    p = tmp_path / "rec.csv"
    write_rtde_csv(rec, p, delimiter=delim)
    back = read_recording(p)
    assert back.meta["format"] == "rtde" and back.missing == []
    assert back.equals(rec, atol=1e-12)


def test_parquet_round_trip_keeps_metadata(tmp_path, rng):
    rec = make_rec(rng)
    rec.write_parquet(tmp_path / "r.parquet")
    back = read_recording(tmp_path / "r.parquet")
    assert back.equals(rec) and back.meta["payload"]["mass"] == 1.5 and back.meta["schema_version"] == 1


def test_dataset_index_filters(tmp_path, rng):
    rows = []
    for k, m in enumerate([0.0, 0.5, 0.5]):
        rec = make_rec(rng)
        rec.meta["payload"]["mass"] = m
        name = f"r{k}.parquet"
        rec.write_parquet(tmp_path / name)
        rows.append(index_row(name, rec))
    write_index(tmp_path, rows, {"protocol": "test"})
    ds = Dataset(tmp_path)
    assert len(ds) == 3 and len(ds.filter(mass=0.5)) == 2 and ds.meta["protocol"] == "test"
    assert ds.load("r0.parquet").n_samples == 50
    with pytest.raises(PayloadIDError, match="no column 'colour'"):
        ds.filter(colour="red")


def test_real_ur10e_files_read(ur10e_data):
    files = sorted(ur10e_data.glob("*.csv"))
    assert len(files) == 10
    for f in files:
        rec = read_recording(f)
        assert rec.meta["format"] == "ur31" and rec.dof == 6
        assert 95 < rec.rate < 105
        assert "q_target" in rec.missing and "current" in rec.signals
        assert np.all(np.diff(rec.t) > 0) and np.all(np.abs(rec["q"]) < 2 * np.pi)
    loaded = read_recording(ur10e_data / "ur-20_02_19_14harm50secLoad.csv")
    assert loaded.n_samples == 5307


def test_truncated_last_line_is_reported_and_skipped(ur10e_data, tmp_path):
    src = ur10e_data / "ur-20_02_19_14harm50sec.csv"
    text = src.read_text().rstrip("\n")
    cut = tmp_path / "cut.csv"
    cut.write_text(text[:-40])  # the last line loses its last fields
    full = read_recording(src)
    rec = read_recording(cut)
    assert rec.n_samples == full.n_samples - 1
    assert np.array_equal(rec["current"], full["current"][:-1])
    assert len(rec.problems) == 1 and "truncated last line" in rec.problems[0] and "cut.csv line" in rec.problems[0]
    r = run("inspect", str(cut))
    assert r.returncode == 0 and "truncated last line" in r.stdout


def _ur31_line(t):
    return ",".join([f"{t:.3f}"] + ["0.1"] * 30)


@pytest.mark.parametrize("content,match", [
    ("timestamp;actual_q_0;actual_q_1\n0;1;2\n", "does not split on commas or spaces"),
    ("time,foo,bar\n0,1,2\n", "needs a 'timestamp' column"),
    ("timestamp,foo_0,bar_0\n0,1,2\n", "none of the columns is a known RTDE joint field"),
    ("\n".join([_ur31_line(0), _ur31_line(0.01).replace("0.1", "nan", 1), _ur31_line(0.02)]), "line 2: column 2 is 'nan'"),
    ("\n".join([_ur31_line(0), _ur31_line(0.02), _ur31_line(0.01), _ur31_line(0.03)]), "line 3: time 0.01 s does not increase"),
    ("1,2,3\n4,5,6\n", "line 1: not a recording payloadid knows"),
    ("\n".join([_ur31_line(0), "1,2", _ur31_line(0.02)]), "line 2: expected 31 fields, found 2"),
])
def test_bad_files_are_one_sentence_naming_file_and_line(tmp_path, content, match):
    p = tmp_path / "bad.csv"
    p.write_text(content)
    with pytest.raises(PayloadIDError, match=match):
        read_recording(p)
    r = run("inspect", str(p))
    assert r.returncode == 2 and "bad.csv" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_binary_file_is_not_a_recording(tmp_path):
    p = tmp_path / "x.csv"
    p.write_bytes(b"\xff\xfe\x00\x01" * 10)
    with pytest.raises(PayloadIDError, match="not a text recording"):
        read_recording(p)


def test_generic_csv_with_mapping(tmp_path):
    p = tmp_path / "g.csv"
    n = 20
    cols = {"time": np.arange(n) * 0.01} | {f"pos{j}": np.full(n, j * 0.1) for j in range(6)}
    import pandas as pd

    pd.DataFrame(cols).to_csv(p, index=False)
    rec = read_recording(p, format="generic", mapping={"t": "time", "q": [f"pos{j}" for j in range(6)]})
    assert rec.signals["q"].shape == (n, 6) and "current" in rec.missing
    with pytest.raises(PayloadIDError, match="mapped column 'nope'"):
        read_recording(p, format="generic", mapping={"t": "time", "q": ["nope"]})
