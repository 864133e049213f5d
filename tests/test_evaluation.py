"""The benchmark: metrics, executors (local and Ray), the report, and the CLI's refusals.
The quick run of every suite and the report in a browser are `slow`."""

import io
import json
import shutil
import socket
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from payloadid.errors import PayloadIDError
from payloadid.evaluation import load_metrics
from payloadid.evaluation.report import html_page, markdown
from payloadid.evaluation.suites import SIZES, SUITES, check_suite
from payloadid.executors import LocalExecutor, get_executor
from tests.conftest import UR10E_DATA
from tests.test_cli_errors import call


def _square(x):
    return x * x


def test_load_metrics_by_hand():
    m = load_metrics([1.1, 2.0, 0.02], [0.06, 0.01, 0.001], [1.0, 2.0, 0.0])
    assert m["rmse_g"] == pytest.approx(np.sqrt((0.1**2 + 0.02**2) / 3) * 1e3)
    assert m["mae_g"] == pytest.approx(0.12 / 3 * 1e3)
    assert m["max_rel_pct"] == pytest.approx(10.0)  # the 0 kg load has no relative error
    assert m["mean_rel_pct"] == pytest.approx(5.0)
    assert m["coverage_2std"] == pytest.approx(2 / 3)  # 0.02 > 2 x 0.001
    assert m["median_std_g"] == pytest.approx(10.0)  # the middle of 1, 10 and 60 g
    assert m["n"] == 3 and m["failed"] == 0


def test_local_executor_keeps_order():
    assert list(LocalExecutor(2).map(_square, range(7))) == [x * x for x in range(7)]
    assert list(LocalExecutor(1).map(_square, [3])) == [9]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_executor_refusals():
    with pytest.raises(PayloadIDError, match="unknown executor"):
        get_executor("dask")
    with pytest.raises(PayloadIDError, match="--address is for --executor ray"):
        get_executor("local", "127.0.0.1:6379")
    pytest.importorskip("ray")
    with pytest.raises(PayloadIDError, match="no Ray cluster answers"):
        get_executor("ray", f"127.0.0.1:{_free_port()}")
    with pytest.raises(PayloadIDError, match="HOST:PORT"):
        get_executor("ray", "nowhere")


def test_suite_names_and_sizes():
    assert set(check_suite("all")) == {"seed2", "seed1", "robust", "limit", "real"}
    assert check_suite("demo") == ["demo"]
    with pytest.raises(PayloadIDError, match="unknown suite 'nope'"):
        check_suite("nope")
    for s in SIZES.values():
        assert s.net["epochs"] >= 1
    assert all(callable(f) and f.description for f in SUITES.values())


def test_every_method_the_tables_name_is_run_when_asked_for():
    """A table's method is trained and tested when asked for, variable K included (the
    benchmark once listed it as not built and showed only the seed's figure)."""
    from payloadid.evaluation.methods import CLASSICAL, LABELS
    from payloadid.evaluation.suites import Context
    from payloadid.neural import ESTIMATORS

    assert set(LABELS) == set(CLASSICAL) | set(ESTIMATORS)
    ctx = Context(SIZES["quick"], methods=["ts", "fno_ffnn_vk"])
    try:
        assert ctx.wanted(["ts", "gp", "fno_ffnn", "fno_ffnn_vk"]) == ["ts", "fno_ffnn_vk"]
    finally:
        ctx.close()
    # and the benchmark's one call trains and tests it (tiny networks on synthetic runs)
    from payloadid.evaluation.methods import Split, evaluate
    from tests.test_neural import CHEAP, FAST, labelled_run

    masses = np.array([0.5, 1.0, 1.5, 2.0] * 2)
    runs = [labelled_run(m, seed=k) for k, m in enumerate(masses)]
    train = Split("train", "ur5", runs, masses, labelled_run(0.0, seed=20))
    test = Split("test", "ur5", [labelled_run(m, seed=30 + k) for k, m in enumerate((0.75, 1.25))],
                 np.array([0.75, 1.25]), train.unloaded)
    r = evaluate("fno_ffnn_vk", train, [test], dict(FAST, **CHEAP["fno_ffnn_vk"]))
    assert r["label"] == "FNO_FFNN, variable K" and r["train_s"] > 0 and r["identify_s"] > 0
    assert all(np.isfinite(r["tests"]["test"]["estimate"])) and np.isfinite(r["tests"]["test"]["metrics"]["rmse_g"])


def test_a_network_reads_a_split_of_its_own_drive_through_its_reference(twin_runs):
    """evaluate(..., calibrate_on='own'), as the mismatch suite calls it: a network reads each
    test split through that split's calibration and calibrates itself on the split's reference
    run (read_known), so that run reads as its mass; with 'train', as recorded."""
    from payloadid.evaluation.methods import Split, evaluate
    from tests.test_neural import FAST

    recs, masses = twin_runs
    masses = np.asarray(masses, float)
    k = np.array([1.0, 1.08, 0.95, 1.0, 1.0, 1.0])  # another drive: its currents are the twin's over k
    other = [type(r)(r.t, {s: v / k if s == "current" else v for s, v in r.signals.items()}, dict(r.meta), [])
             for r in recs]
    train = Split("train", "ur5", recs[:3], masses[:3], recs[3])
    test = Split("test", "ur5", other[4:], masses[4:], other[3], other[5], 2.0)
    settings = {**FAST, "epochs": 3, "window": 512, "hop": 64, "predict_hop": 64}
    own = evaluate("physics_fno", train, [test], settings, calibrate_on="own")["tests"]["test"]
    plain = evaluate("physics_fno", train, [test], settings)["tests"]["test"]
    assert own["calibration_refused"] is None and plain["calibration_refused"] is None
    assert own["estimate"][1] == pytest.approx(2.0, abs=1e-9)  # the reference run itself
    assert abs(own["estimate"][0] - 1.0) < abs(plain["estimate"][0] - 1.0)


@pytest.mark.parametrize("args,needle", [
    (["benchmark", "nope", "--out", "OUT"], "unknown suite 'nope'"),
    (["benchmark", "seed2", "--out", "OUT", "--methods", "ts,magic"], "unknown method(s) magic"),
    (["benchmark", "seed2", "--out", "OUT", "--executor", "dask"], "unknown executor 'dask'"),
    (["benchmark", "seed2", "--out", "FULL"], "exists and is not empty; pass --force"),
])
def test_benchmark_refusals(tmp_path, args, needle):
    full = tmp_path / "full"
    full.mkdir()
    (full / "x").write_text("keep me")
    args = [str(tmp_path / "out") if a == "OUT" else str(full) if a == "FULL" else a for a in args]
    rc, out, err = call(*args)
    assert rc == 2, (out, err)
    assert needle in out + err and "Traceback" not in out + err
    assert (full / "x").read_text() == "keep me"


def test_benchmark_refuses_a_ray_address_that_does_not_answer(tmp_path):
    pytest.importorskip("ray")
    rc, out, err = call("benchmark", "limit", "--quick", "--out", str(tmp_path / "o"), "--executor", "ray",
                        "--address", f"127.0.0.1:{_free_port()}")
    assert rc == 2 and "no Ray cluster answers at 127.0.0.1:" in out + err, (out, err)


def test_report_from_a_results_document(tmp_path):
    """The report writers on a hand-made document: tables, theirs columns, inline figures."""
    import matplotlib

    matplotlib.use("Agg")
    from payloadid.evaluation import figures

    (tmp_path / "figures").mkdir()
    png = figures.sweep([1, 2, 3], {"a": [1.0, 2.0, 4.0]}, "x", "y", "t")
    (tmp_path / "figures" / "f.png").write_bytes(png)
    doc = {"title": "t & u", "command": "payloadid benchmark x", "suite": "x", "sizes": {"name": "quick"}, "seed": 0,
           "executor": {"executor": "local"}, "software": {"python": "3"}, "machine": {"platform": "p", "cpus": 2},
           "date": "2026-01-01", "wall_s": 1.0,
           "suites": {"x": {"description": "d", "parts_s": {"total": 1.0}, "notes": ["n"],
                            "tables": [{"name": "a", "title": "A", "columns": ["m", "ours", "theirs: v"],
                                        "rows": [["TS", 1.5, 2.0], ["FNO", None, 3.0]], "note": "",
                                        "theirs": ["theirs: v"]}],
                            "figures": {"f": {"caption": "c", "file": "figures/f.png"}}}}}
    page = html_page(doc, tmp_path)
    assert "t &amp; u" in page and "class=theirs" in page and "data:image/png;base64," in page
    _Parser().feed(page)
    md = markdown(doc)
    assert "| TS | 1.5 | 2 |" in md and "| FNO | - | 3 |" in md and "![c](figures/f.png)" in md


class _Parser(HTMLParser):
    """Fails on tags closed out of order."""

    VOID = {"meta", "img", "br", "hr", "link", "input"}

    def __init__(self):
        super().__init__()
        self.stack = []

    def handle_starttag(self, tag, attrs):
        if tag not in self.VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag):
        assert self.stack and self.stack[-1] == tag, f"</{tag}> closes {self.stack[-1:]}"
        self.stack.pop()

    def close(self):
        super().close()
        assert not self.stack, f"unclosed {self.stack}"


def _finite_tables(doc):
    for name, s in doc["suites"].items():
        assert s["tables"], name
        for t in s["tables"]:
            if name == "real" and not t["rows"]:
                continue
            assert t["rows"], (name, t["name"])
            ours = [k for k, c in enumerate(t["columns"]) if c not in t["theirs"]]
            numbers = [row[k] for row in t["rows"] for k in ours if isinstance(row[k], (int, float))]
            assert numbers and all(np.isfinite(numbers)), (name, t["name"])
            for row in t["rows"]:
                assert len(row) == len(t["columns"]), (name, t["name"], row)


def test_results_of_a_method_run_once_a_split_keep_every_split():
    """The mismatch suite runs each classical method once a member: results.json keeps every
    member's tests under the method's label, not the last one's."""
    from payloadid.evaluation.suites import _raw

    runs = [{"method": "ts", "label": "TS", "identify_s": k, "history": [1], "tests": {f"m{k}": {"estimate": [k]}}}
            for k in range(3)]
    raw = _raw(runs)
    assert list(raw) == ["TS"] and list(raw["TS"]["tests"]) == ["m0", "m1", "m2"]
    assert raw["TS"]["identify_s"] == 0 and "history" not in raw["TS"] and list(runs[0]["tests"]) == ["m0"]


def _real_folder(tmp_path, ur10e_data) -> Path:
    """The real pair as a user would hand it in: the files and labels.csv (masses from the data's README)."""
    d = tmp_path / "real"
    d.mkdir()
    for f in ("ur-20_02_19_14harm50sec.csv", "ur-20_02_19_14harm50secLoad.csv"):
        shutil.copy(ur10e_data / f, d / f)
    (d / "labels.csv").write_text("file,mass_kg\nur-20_02_19_14harm50sec.csv,0\nur-20_02_19_14harm50secLoad.csv,2.805\n")
    return d


@pytest.mark.slow
def test_benchmark_quick_every_suite_and_the_report_in_a_browser(tmp_path):
    real = _real_folder(tmp_path, UR10E_DATA) if UR10E_DATA.is_dir() else None
    out = tmp_path / "bench"
    args = ["benchmark", "all", "--quick", "--out", str(out), "--methods", "ts,pd,ffnn,fno,fno_ffnn,physics_fno"]
    rc, out_, err = call(*args, *(["--real-data", str(real)] if real else []))
    assert rc == 0, (out_, err)
    doc = json.loads((out / "results.json").read_text())
    assert set(doc["suites"]) == {"seed2", "seed1", "robust", "limit", "real"}
    assert doc["software"]["payloadid"] and doc["machine"]["cpus"] >= 1 and doc["wall_s"] > 0
    _finite_tables(doc)
    for s in doc["suites"].values():
        assert all(v >= 0 for v in s["parts_s"].values())
        for f in s["figures"].values():
            png = (out / f["file"]).read_bytes()
            assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 2000
    theirs = [t for s in doc["suites"].values() for t in s["tables"] if t["theirs"]]
    assert any(row[t["columns"].index("theirs: RMSE kg")] == 0.218 for t in theirs if t["name"] == "seed1_table3"
               for row in t["rows"])
    if real:
        rows = next(t for t in doc["suites"]["real"]["tables"] if t["name"] == "real")["rows"]
        assert len(rows) == 4 and all(abs(r[5]) < 10 for r in rows)  # error %, both halves, TS and PD
    page = (out / "report.html").read_text()
    p = _Parser()
    p.feed(page)
    p.close()
    assert "http://" not in page and "https://" not in page  # opens with no network
    _render(out / "report.html", tmp_path / "shot.png")


def _render(page: Path, shot: Path):
    """The report in headless Chromium: no console errors, and a screenshot that is not blank."""
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("Debian's chromium is not installed (.ci/run installs it)")
    sync = pytest.importorskip("playwright.sync_api")
    errors = []
    with sync.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=[
            "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync"])
        try:
            tab = browser.new_page(viewport={"width": 1200, "height": 900})
            tab.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            tab.on("pageerror", lambda e: errors.append(str(e)))
            tab.goto(page.as_uri())
            tab.wait_for_load_state("load")
            images = tab.evaluate("Array.from(document.images).map(i => i.naturalWidth)")
            tab.screenshot(path=str(shot), full_page=False)
        finally:
            browser.close()
    assert not errors, errors
    assert images and all(w > 0 for w in images)  # every inline figure decoded
    import matplotlib.image as mpimg

    px = mpimg.imread(io.BytesIO(shot.read_bytes()), format="png")
    assert px.std() > 0.05  # not a blank page


@pytest.mark.slow
def test_ray_and_local_give_the_same_dataset(tmp_path):
    """The same seeds on a local Ray instance (2 CPUs, started here) and on local processes."""
    pytest.importorskip("ray")
    from dataclasses import replace

    from payloadid.executors import RayExecutor
    from payloadid.recording.dataset import Dataset
    from payloadid.sim import PROTOCOLS, simulate

    proto = replace(PROTOCOLS["seed2-ur5"], loads=(0.0, 1.0, 2.0), repetitions=1, duration=6.0)
    simulate(proto, tmp_path / "local", executor=LocalExecutor(2), design_maxiter=3)
    ex = RayExecutor(workers=2)
    try:
        simulate(proto, tmp_path / "ray", executor=ex, design_maxiter=3)
    finally:
        ex.close()
    a, b = Dataset(tmp_path / "local"), Dataset(tmp_path / "ray")
    assert list(a.index["file"]) == list(b.index["file"]) and len(a.index) == 3
    for f in a.index["file"]:
        assert a.load(f).equals(b.load(f))


def _docs_table(text: str, after: str) -> list[list[str]]:
    """The first Markdown table after the line that starts with `after`, header row first."""
    lines = text.splitlines()
    i = next(k for k, line in enumerate(lines) if line.startswith(after))
    while not lines[i].startswith("|"):
        i += 1
    rows = []
    while i < len(lines) and lines[i].startswith("|"):
        rows.append([c.strip() for c in lines[i].strip("|").split("|")])
        i += 1
    return [rows[0]] + rows[2:]  # without the --- row


def test_the_headline_of_the_benchmarks_page_is_the_stored_full_run():
    """docs/BENCHMARKS.md's headline table and bound multiples are those of the results.json beside
    its report: a re-run that replaces the report without its headline fails here."""
    root = Path(__file__).resolve().parents[1]
    doc = (root / "docs" / "BENCHMARKS.md").read_text()
    res = json.loads((root / "docs" / "benchmark" / "results.json").read_text())
    unseen = next(t for t in res["suites"]["seed2"]["tables"] if t["name"] == "seed2_unseen")
    cols, stored = unseen["columns"], {r[0]: r for r in unseen["rows"]}
    table = _docs_table(doc, "Headline figures")
    head, rows = table[0], table[1:]
    # the headline's label without its parenthesis ("TS (calibrated on the 2 kg run)") names the row
    shown = {r[0].split(" (")[0]: r for r in rows}
    assert set(shown) == set(stored)
    for name, r in shown.items():
        for h, cell in zip(head[1:], r[1:]):
            key = {"coverage 2 std": "coverage 2 std %"}.get(h, h)
            if key not in cols or h == "theirs":
                continue
            want = stored[name][cols.index(key)]
            if want is None:  # a cell the report leaves empty (TS has no exported graph)
                assert not cell, (name, h)
                continue
            got = float(cell.replace("%", "").strip()) if cell else 0.0
            assert got == pytest.approx(want, abs=0.51 if key == "identify ms" else 1e-9), (name, h)
    assert res["date"][:10] in doc.split("Headline figures")[0]  # the run the section names
    limit = next(t for t in res["suites"]["limit"]["tables"] if t["name"] == "limit")
    ratio = {r[1]: r[4] for r in limit["rows"] if r[0] == "seed2-ur5-unseen"}
    line = next(p for p in doc.split("\n\n") if p.startswith("The Cramer-Rao bound on these runs"))
    for name, x in ratio.items():
        assert f"{name} {x:g}x" in " ".join(line.split()), name
