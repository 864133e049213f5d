"""The benchmark's suites: the seeds' experiments re-run on the twin, the model-mismatch
suite, the physical limit and the real recordings, each a registered function of a
Context that returns tables (with the seed's published figures beside ours) and figures."""

from __future__ import annotations

import json
import os
import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from payloadid.errors import PayloadIDError
from payloadid.evaluation import figures, published
from payloadid.evaluation.methods import (CLASSICAL, LABELS, Split, check_methods, evaluate_job,
                                          split_from)
from payloadid.evaluation.metrics import SMALL_LOAD, load_metrics
from payloadid.executors import LocalExecutor
from payloadid.identification import METHODS, calibrate
from payloadid.identification.crlb import crlb_difference, twin_noise
from payloadid.neural import DEFAULT_MODEL
from payloadid.neural.data import read_labels
from payloadid.neural.estimator import PHYSICS_MODELS
from payloadid.recording import Recording, read_recording
from payloadid.recording.dataset import Dataset
from payloadid.robots import get_robot
from payloadid.signal.prepare import split_halves
from payloadid.sim import PROTOCOLS, TwinConfig, simulate
from payloadid.sim.protocols import _steps
from payloadid.sim.suite import SUITE, run_member


@dataclass(frozen=True)
class Sizes:
    """How big each suite runs: `quick` for a check in minutes, `full` for the report."""
    name: str
    net: dict  # settings of every network
    study_net: dict  # the networks of seed 2's studies (K, samples, signals): many trainings, a lighter budget
    seed2_reps: int  # repetitions of each training load
    unseen_step: float  # kg between the unseen test loads
    k_sweep: tuple[int, ...]
    sample_sizes: tuple[int, ...]  # samples a run (the runs have 2400)
    signal_sets: tuple[str, ...]
    seed1_step: float  # kg between the QH165 loads
    general_step: float  # kg between the loads of the 80 % generalisation test
    multirobot_steps: int  # loads per robot, 0 to rated
    dynamic_loads: tuple[float, ...]
    robust_members: int  # first N members of the mismatch suite
    crlb_every: int  # bound computed on every N-th test run
    design_maxiter: int  # excitation optimiser iterations (the protocols use 60)
    duration_factor: float = 1.0  # runs this share of the protocol's length (quick: shorter runs)

    def __post_init__(self):
        if not 0 < self.duration_factor <= 1:
            raise PayloadIDError(f"sizes {self.name}: duration_factor must be in (0, 1].")
        if self.seed2_reps < 1 or self.robust_members < 1 or self.crlb_every < 1 or self.multirobot_steps < 3:
            raise PayloadIDError(f"sizes {self.name}: counts must be positive (multirobot_steps >= 3).")


SIZES = {
    "quick": Sizes("quick", dict(epochs=6, hop=128, predict_hop=256, width=16, patience=25),
                   dict(epochs=6, hop=128, predict_hop=256, width=16, patience=25), seed2_reps=1,
                   unseen_step=0.5, k_sweep=(4, 16), sample_sizes=(800, 2400, 3200), signal_sets=("3", "9"),
                   seed1_step=1.0, general_step=0.5, multirobot_steps=4, dynamic_loads=(0.0, 10.0, 20.0),
                   robust_members=3, crlb_every=4, design_maxiter=5, duration_factor=0.5),
    "full": Sizes("full", dict(epochs=150, hop=32, predict_hop=64, width=32, patience=25),
                  dict(epochs=40, hop=64, predict_hop=64, width=32, patience=10), seed2_reps=2,
                  unseen_step=0.05, k_sweep=(4, 8, 12, 16, 20, 24), sample_sizes=(800, 1600, 2400, 3200, 3600),
                  signal_sets=("3", "6", "9"), seed1_step=0.5, general_step=0.25, multirobot_steps=15,
                  dynamic_loads=(0.0, 5.0, 10.0, 15.0, 20.0), robust_members=len(SUITE), crlb_every=4, design_maxiter=60),
}

# The main job of the README: a small UR5 dataset, TS and the default network (<= 3 min on 2 cores).
SIZES["demo"] = replace(SIZES["quick"], name="demo", net=dict(epochs=25, hop=96, predict_hop=64, width=32, patience=8),
                        seed2_reps=2, unseen_step=0.25, crlb_every=2, design_maxiter=20, duration_factor=1.0)

SUITES: dict[str, callable] = {}
HIDDEN = ("demo",)  # not part of 'all'


def suite(name: str, description: str):
    def deco(fn):
        fn.description = description
        SUITES[name] = fn
        return fn
    return deco


def check_suite(name: str) -> list[str]:
    """'all', one suite or several, comma-separated, in order."""
    if name == "all":
        return [n for n in SUITES if n not in HIDDEN]
    names = [n.strip() for n in name.split(",") if n.strip()]
    bad = [n for n in names if n not in SUITES] or ([] if names else [name])
    if bad:
        raise PayloadIDError(f"unknown suite {bad[0]!r}; known: {', '.join(n for n in SUITES if n not in HIDDEN)}, all.")
    return list(dict.fromkeys(names))


@dataclass
class Table:
    name: str
    title: str
    columns: list[str]
    rows: list[list]
    note: str = ""
    theirs: tuple[str, ...] = ()  # the columns holding a seed's published figure

    def to_dict(self) -> dict:
        return {"name": self.name, "title": self.title, "columns": self.columns, "rows": self.rows,
                "note": self.note, "theirs": list(self.theirs)}


@dataclass
class SuiteResult:
    name: str
    tables: list[Table] = field(default_factory=list)
    figures: dict[str, tuple[str, bytes]] = field(default_factory=dict)  # name -> (caption, PNG)
    parts: dict[str, float] = field(default_factory=dict)  # wall time of each part, s
    notes: list[str] = field(default_factory=list)
    raw: dict = field(default_factory=dict)  # every estimate, for results.json


class Context:
    """What every suite shares: sizes, seed, executor, the methods asked for, a cache of
    simulated datasets and of method results (a later suite reuses an earlier one's)."""

    def __init__(self, sizes: Sizes, seed: int = 0, executor=None, methods=None, real_data: Path | None = None,
                 log=print, workdir: Path | None = None):
        self.sizes, self.seed, self.log = sizes, seed, log
        self.executor = executor or LocalExecutor()
        self.methods = None if methods is None else check_methods(methods)
        self.real_data = real_data
        self._tmp = tempfile.TemporaryDirectory(prefix="payloadid-bench-") if workdir is None else None
        self.workdir = Path(workdir or self._tmp.name)
        self._data: dict[str, tuple[list, np.ndarray]] = {}
        self._results: dict[str, dict] = {}

    def close(self):
        if self._tmp is not None:
            self._tmp.cleanup()

    def wanted(self, names) -> list[str]:
        """The methods a table would show, in its order, as asked."""
        return [n for n in names if self.methods is None or n in self.methods]

    def dataset(self, proto, cfg: TwinConfig | None = None) -> tuple[list[Recording], np.ndarray]:
        proto = replace(proto, duration=round(proto.duration * self.sizes.duration_factor, 3))
        key = json.dumps([repr(proto), None if cfg is None else cfg.to_dict(), self.seed], sort_keys=True, default=str)
        if key not in self._data:
            folder = self.workdir / f"data{len(self._data):03d}"
            t0 = time.perf_counter()
            simulate(proto, folder, seed=self.seed, cfg=cfg, executor=self.executor,
                     design_maxiter=self.sizes.design_maxiter)
            ds = Dataset(folder)
            runs = [ds.load(f) for f in ds.index["file"]]
            self._data[key] = (runs, np.nan_to_num(ds.index["mass"].to_numpy(float)))
            self.log(f"  simulated {proto.name}: {len(runs)} runs ({time.perf_counter() - t0:.0f} s)")
        return self._data[key]

    def net_settings(self, study: bool = False, **over) -> dict:
        """Every network's settings (study: those of seed 2's sweeps); one torch thread a job
        when jobs run side by side."""
        parallel = not isinstance(self.executor, LocalExecutor) or (self.executor.workers or os.cpu_count() or 1) > 1
        base = self.sizes.study_net if study else self.sizes.net
        return dict(base, seed=self.seed, **({"threads": 1} if parallel else {}), **over)

    def run(self, jobs: list[tuple]) -> list[dict]:
        """evaluate() of each (method, train, tests, settings, calibrate_on), on the executor,
        each result cached by what it was run on."""
        keys = [json.dumps([j[0], j[1].label, [t.label for t in j[2]], j[3], j[4]], sort_keys=True, default=str)
                for j in jobs]
        todo = [(k, j) for k, j in zip(keys, jobs) if k not in self._results]
        todo = list({k: j for k, j in todo}.items())
        if todo:
            t0 = time.perf_counter()
            for (k, _), res in zip(todo, self.executor.map(evaluate_job, [j for _, j in todo])):
                self._results[k] = res
            self.log(f"  {len(todo)} method run(s): {', '.join(sorted({j[0] for _, j in todo}))} "
                     f"({time.perf_counter() - t0:.0f} s)")
        return [self._results[k] for k in keys]


@contextmanager
def part(res: SuiteResult, name: str):
    t0 = time.perf_counter()
    yield
    res.parts[name] = round(time.perf_counter() - t0, 2)


def _f(x, digits=2):
    if x is None:
        return None
    x = float(x)
    return round(x, digits) if np.isfinite(x) else None


def _ratio(a, b):
    """a / b to 2 significant digits (a network 30x slower than TS reads 0.033, not 0)."""
    return float(f"{a / b:.2g}") if a and b and np.isfinite(a / b) else None


def _method_rows(results: list[dict], test: str, ts_s: float | None) -> list[list]:
    rows = []
    for r in results:
        m = r["tests"][test]["metrics"]
        rows.append([r["label"], _f(m["rmse_g"], 1), _f(m["mae_g"], 1), _f(m["max_rel_pct"]), _f(m["mean_rel_pct"]),
                     _f(m["r_error_load"]), _f(m["coverage_2std"] * 100, 0), _f(r["identify_s"] * 1e3, 2),
                     _ratio(ts_s, r["identify_s"]), *_graph_cells(r, ts_s), _f(r["train_s"], 1)])
    return rows


def _graph_cells(r: dict, ts_s: float | None) -> list:
    """A network's exported graph: ms a window (ONNX Runtime, one thread) and TS's time on the
    run over it; none for TS and a model that is not one graph."""
    g = r.get("graph_window_s")
    return [_f(g * 1e3, 3) if g is not None else None, _ratio(ts_s, g) if g is not None else None]


METHOD_COLUMNS = ["method", "RMSE g", "MAE g", "max rel % (>= 0.5 kg)", "mean rel %", "r (error, load)",
                  "coverage 2 std %", "identify ms", "TS time / this", "ONNX ms a window", "TS time / ONNX window",
                  "train s"]


def _raw(results: list[dict]) -> dict:
    """Each method's results by its label; a method run once per test split (the mismatch
    suite's classical methods, one run a member) has every split's tests under its label, its
    other fields from its first run (each test keeps its own identify_s)."""
    out: dict[str, dict] = {}
    for r in results:
        row = {k: v for k, v in r.items() if k != "history"}
        if r["label"] in out:
            out[r["label"]]["tests"].update(row["tests"])
        else:
            out[r["label"]] = dict(row, tests=dict(row["tests"]))
    return out


def _ts_time(results) -> float | None:
    return next((r["identify_s"] for r in results if r["method"] == "ts"), None)


# ---- seed 2 ---------------------------------------------------------------------------------
def _seed2_splits(ctx: Context) -> tuple[Split, Split]:
    s = ctx.sizes
    runs, m = ctx.dataset(replace(PROTOCOLS["seed2-ur5"], repetitions=s.seed2_reps))
    train = split_from("seed2-ur5", "ur5", runs, m, reference_mass=2.0)
    uruns, um = ctx.dataset(replace(PROTOCOLS["seed2-ur5-unseen"], loads=_steps(4.0, s.unseen_step)))
    return train, Split("seed2-ur5-unseen", "ur5", uruns, um, train.unloaded)


SEED2_SAMPLES = 2400  # samples in one seed-2 run (19.2 s at 125 Hz); a shorter quick run keeps the shares


def _resized(split: Split, n: int, rng) -> Split:
    """Seed 2 Table 4: fewer samples a run (rows kept at random) or more (the run averaged every
    3, and then also every 6, rows, added as extra runs)."""
    def keep(r: Recording, idx) -> Recording:
        return Recording(r.t[idx], {k: v[idx] for k, v in r.signals.items()}, dict(r.meta), [])

    def averaged(r: Recording, k: int) -> Recording:
        m = r.n_samples // k * k
        avg = lambda a: a[:m].reshape(m // k, k, *a.shape[1:]).mean(axis=1)  # noqa: E731
        return Recording(avg(r.t), {s: avg(v) for s, v in r.signals.items()}, dict(r.meta), [])

    base = SEED2_SAMPLES
    if n < base:
        pick = lambda r: keep(r, np.sort(rng.choice(r.n_samples, int(r.n_samples * n / base), replace=False)))  # noqa: E731
        return replace(split, label=f"{split.label}/n{n}", runs=[pick(r) for r in split.runs],
                       unloaded=pick(split.unloaded))
    extra_k = [k for k, top in ((3, base + base // 3), (6, base + base // 3 + base // 6)) if n >= top]
    runs = list(split.runs) + [averaged(r, k) for k in extra_k for r in split.runs + [split.unloaded]]
    masses = np.r_[split.masses, np.tile(np.r_[split.masses, 0.0], len(extra_k))]
    return replace(split, label=f"{split.label}/n{n}", runs=runs, masses=masses)


@suite("seed2", "Seed 2 on the UR5 twin: every method on the unseen loads and the 2 kg load (Table 6, Fig. 13-14), "
                "the kept modes K (Fig. 7), sample sizes (Table 4), signal sets (Table 5)")
def seed2(ctx: Context) -> SuiteResult:
    res = SuiteResult("seed2")
    s = ctx.sizes
    with part(res, "data"):
        train, test = _seed2_splits(ctx)
    order = ["ts", "gp", "pd", "fcn", "ffnn", "fno", "pinn", "fno_ffnn", "fno_ffnn_vk", "physics_fno"]
    built = ctx.wanted(order)
    with part(res, "methods"):
        results = ctx.run([(m, train, [test], ctx.net_settings(), "train") for m in built])
    ts_s = _ts_time(results)
    rows = _method_rows(results, test.label, ts_s)
    for r in rows:
        key = next(k for k, v in LABELS.items() if v == r[0])
        mae = published.SEED2_UNSEEN_MAE.get(key)
        r += [None if mae is None else mae * 1e3]
    res.tables.append(Table(
        "seed2_unseen", f"Unseen loads 0-4 kg every {s.unseen_step:g} kg (seed 2 Fig. 13-14, 16)",
        METHOD_COLUMNS + ["theirs: MAE g (seed 2 Fig. 16)"], rows,
        f"Trained on {len(train.runs) + 1} runs of 9 loads 0-4 kg ({_settings_text(s.net)}); TS / GP / PD "
        f"calibrated on the training set's "
        f"unloaded and 2 kg runs. Seed 2 states a mean error of 38 g for FNO_FFNN and 23 g with a variable K, and "
        f"under {published.SEED2_VK_MAX_REL_ABOVE_05:g} % above 0.5 kg.",
        theirs=("theirs: MAE g (seed 2 Fig. 16)",)))
    two = [k for k, m in enumerate(test.masses) if abs(m - 2.0) < 1e-9]
    if two:
        k = two[0]
        rows2 = []
        for r in results:
            e = r["tests"][test.label]["estimate"][k]
            rows2.append([r["label"], _f(e, 4), _f((e - 2.0) * 1e3, 1), _f((e - 2.0) / 2.0 * 100, 3),
                          _f(r["identify_s"] * 1e3, 2), _ratio(ts_s, r["identify_s"])])
        res.tables.append(Table(
            "seed2_2kg", "The 2 kg load, a new run of a trained load (seed 2 Table 6)",
            ["method", "estimate kg", "error g", "relative error %", "identify ms", "TS time / this"], rows2,
            f"Seed 2's Table 6 did not survive in the text we hold; it states a network identification under "
            f"{published.SEED2_PREDICT_MS:g} ms, about {published.SEED2_SPEEDUP:g} times faster than the "
            "dynamics-based methods."))
    res.figures["seed2_unseen"] = ("Predicted against true load on the unseen loads, and the relative error",
                                   figures.predicted_vs_true(results, test.label, "seed 2, unseen loads (UR5 twin)"))
    if any(r.get("history") for r in results):
        res.figures["seed2_loss"] = ("Loss curves (MSE of the normalised mass, training and held-out runs)",
                                     figures.loss_curves(results, "training on seed2-ur5"))
    study = "fno_ffnn" if ctx.methods is None or "fno_ffnn" in ctx.methods else None
    if study:
        with part(res, "K sweep"):
            ks = [k for k in s.k_sweep if k <= s.net.get("window", 512) // 2 + 1]
            kr = ctx.run([(study, train, [test], ctx.net_settings(study=True, modes=k), "train") for k in ks])
        res.tables.append(Table("seed2_k", "Kept Fourier modes K, FNO_FFNN (seed 2 Fig. 7)",
                                ["K", "RMSE g", "MAE g", "max rel % (>= 0.5 kg)", "train s"],
                                [[k, _f(r["tests"][test.label]["metrics"]["rmse_g"], 1),
                                  _f(r["tests"][test.label]["metrics"]["mae_g"], 1),
                                  _f(r["tests"][test.label]["metrics"]["max_rel_pct"]), _f(r["train_s"], 1)]
                                 for k, r in zip(ks, kr)],
                                "Seed 2 shows the error high at small K, low and flat in a middle range and rising "
                                "again at large K (a figure, no numbers). The studies' networks train with "
                                f"{_settings_text(s.study_net)}."))
        res.figures["seed2_k"] = ("RMSE against K", figures.sweep(
            ks, {"FNO_FFNN": [r["tests"][test.label]["metrics"]["rmse_g"] for r in kr]}, "kept modes K", "RMSE (g)",
            "seed 2 Fig. 7: kept modes"))
        with part(res, "sample sizes"):
            rng = np.random.default_rng(ctx.seed)
            splits = [_resized(train, n, rng) for n in s.sample_sizes]
            sr = ctx.run([(study, sp, [test], ctx.net_settings(study=True), "train") for sp in splits])
        res.tables.append(Table(
            "seed2_samples", "Samples a run, FNO_FFNN (seed 2 Table 4, Fig. 10)",
            ["samples", "training runs", "RMSE g", "mean rel %", "std of rel error %", "identify ms"],
            [[n, len(sp.runs) + 1, _f(r["tests"][test.label]["metrics"]["rmse_g"], 1),
              _f(r["tests"][test.label]["metrics"]["mean_rel_pct"]), _f(_rel_std(r, test.label)),
              _f(r["identify_s"] * 1e3, 2)] for n, sp, r in zip(s.sample_sizes, splits, sr)],
            "Below 2400: that share of each run's samples kept at random. 3200: the runs averaged every 3 samples "
            "added as extra runs; 3600: and every 6. Seed 2 finds 3200 (augmented) best and every prediction "
            "under 2 ms."))
        res.figures["seed2_samples"] = ("Error against samples a run", figures.sweep(
            list(s.sample_sizes), {"FNO_FFNN": [r["tests"][test.label]["metrics"]["mean_rel_pct"] for r in sr]},
            "samples a run", "mean relative error (%)", "seed 2 Table 4 / Fig. 10", categorical=True))
        with part(res, "signal sets"):
            gr = ctx.run([(study, train, [test], ctx.net_settings(study=True, signals=g), "train")
                          for g in s.signal_sets])
        res.tables.append(Table(
            "seed2_signals", "Signals a joint, FNO_FFNN (seed 2 Table 5, Fig. 11)",
            ["signals a joint", "RMSE g", "mean rel % (>= 0.5 kg)", "train s", "theirs: mean rel %"],
            [[g, _f(r["tests"][test.label]["metrics"]["rmse_g"], 1),
              _f(r["tests"][test.label]["metrics"]["mean_rel_pct"]), _f(r["train_s"], 1),
              published.SEED2_SIGNAL_SETS[g]] for g, r in zip(s.signal_sets, gr)],
            "3: actual position, velocity, current; 6: and the targets; 9: all nine (payloadid.neural.data).",
            theirs=("theirs: mean rel %",)))
        res.figures["seed2_signals"] = ("Error against signals a joint", figures.bars(
            list(s.signal_sets), {"ours": [r["tests"][test.label]["metrics"]["mean_rel_pct"] for r in gr],
                                  "theirs (seed 2)": [published.SEED2_SIGNAL_SETS[g] for g in s.signal_sets]},
            "mean relative error (%)", "seed 2 Table 5 / Fig. 11", logy=True))
        res.raw["studies"] = {"k": _raw(kr), "samples": _raw(sr), "signals": _raw(gr)}
    res.raw["methods"] = _raw(results)
    return res


def _settings_text(d: dict) -> str:
    return ", ".join(f"{k} {v}" for k, v in d.items())


def _rel_std(r: dict, label: str) -> float:
    t = r["tests"][label]
    x, y = np.asarray(t["truth"]), np.asarray(t["estimate"])
    big = x >= SMALL_LOAD
    return float(np.std((y[big] - x[big]) / x[big]) * 100)


# ---- seed 1 ---------------------------------------------------------------------------------
def _reps(runs, masses, label, robot, scenario=None):
    """Training split of repetition 0, test split of repetition 1 (the same loads, new runs)."""
    reps = np.array([int(Path(str(r.meta.get("source", ""))).stem.rsplit("_r", 1)[-1]) for r in runs])
    scen = np.array([str(r.meta.get("scenario", "")) for r in runs])
    ok = np.ones(len(runs), bool) if scenario is None else np.array([s.endswith("/" + scenario) for s in scen])
    tr = [k for k in range(len(runs)) if ok[k] and reps[k] == 0]
    te = [k for k in range(len(runs)) if ok[k] and reps[k] == 1]
    train = split_from(f"{label}/train", robot, [runs[k] for k in tr], masses[tr],
                       reference_mass=float(np.median(masses[tr])))
    test_m = masses[te]
    u = [k for k, m in zip(te, test_m) if m == 0]
    keep = [k for k in te if k not in u[:1]]
    return train, Split(f"{label}/test", robot, [runs[k] for k in keep], masses[keep],
                        runs[u[0]] if u else train.unloaded)


@suite("seed1", "Seed 1: the QH165 per-load predictions and metrics (Tables 2-3), the ablation (Table 4), 80 % of "
                "the load range for training (Fig. 13), three more robots (Table 5), dynamic scenarios (Table 6)")
def seed1(ctx: Context) -> SuiteResult:
    res = SuiteResult("seed1")
    s = ctx.sizes
    order = ["ts", "gp", "fno", "fcn", "ffnn", "pinn", "fada_fno", "fada_fno_cnn", "physics_fno"]
    built = ctx.wanted(order)
    with part(res, "QH165"):
        proto = replace(PROTOCOLS["seed1-qh165"], loads=_steps(4.0, s.seed1_step), repetitions=2)
        runs, m = ctx.dataset(proto)
        train, test = _reps(runs, m, "seed1-qh165", "efort_qh165")
        results = ctx.run([(n, train, [test], ctx.net_settings(), "train") for n in built])
    loads = [float(x) for x in sorted(set(test.masses))]
    rows = []
    for r in results:
        t = r["tests"][test.label]
        est = {float(x): e for x, e in zip(t["truth"], t["estimate"])}
        rows.append([r["label"], "ours"] + [_f(est.get(x), 4) for x in loads])
    shown = set(built)
    for n, vals in published.SEED1_TABLE2.items():
        if n in shown:
            pv = dict(zip(published.SEED1_TABLE2_LOADS, vals))
            rows.append([LABELS[n], "theirs (seed 1)"] + [pv.get(x) for x in loads])
    res.tables.append(Table("seed1_table2", "Predicted load per model, QH165 twin (seed 1 Table 2)",
                            ["method", "whose"] + [f"{x:g} kg" for x in loads], rows,
                            "Ours: a second run of each trained load (repetition 1), trained on repetition 0; TS / "
                            "GP calibrated on repetition 0's unloaded and middle-load runs.",
                            theirs=("whose",)))
    rows3 = []
    for r in results:
        mt = r["tests"][test.label]["metrics"]
        pub = published.SEED1_TABLE3.get(r["method"], (None,) * 4)
        rows3.append([r["label"], _f(mt["rmse_g"] / 1e3, 4), _f(mt["mae_g"] / 1e3, 4), _f(mt["max_rel_pct"]),
                      _f(mt["r_error_load"]), _f(mt["coverage_2std"] * 100, 0), _f(r["identify_s"] * 1e3, 2), *pub])
    th = ("theirs: RMSE kg", "theirs: MAE kg", "theirs: max rel %", "theirs: r")
    res.tables.append(Table("seed1_table3", "Load prediction metrics, QH165 twin (seed 1 Table 3)",
                            ["method", "RMSE kg", "MAE kg", "max rel % (>= 0.5 kg)", "r (error, load)",
                             "coverage 2 std %", "identify ms", *th], rows3,
                            "Seed 1 takes the largest relative error over all loads (0 kg included, where it is "
                            "not defined); ours is over loads from 0.5 kg.", theirs=th))
    abl_built = ctx.wanted(["fno", "fada_fno", "fada_fno_cnn"])
    rows4 = [[r["label"], _f(r["tests"][test.label]["metrics"]["rmse_g"] / 1e3, 4),
              _f(r["tests"][test.label]["metrics"]["mae_g"] / 1e3, 4),
              _f(r["tests"][test.label]["metrics"]["max_rel_pct"]), *published.SEED1_TABLE4[r["method"]]]
             for r in results if r["method"] in abl_built]
    res.tables.append(Table("seed1_table4", "Ablation: FNO, FADA-FNO, FADA-FNO + CNN (seed 1 Table 4)",
                            ["method", "RMSE kg", "MAE kg", "max rel %", *th], rows4,
                            "", theirs=th))
    res.figures["seed1_qh165"] = ("Predicted against true load, QH165 twin", figures.predicted_vs_true(
        results, test.label, "seed 1, QH165 twin"))
    with part(res, "generalisation"):
        proto = replace(PROTOCOLS["seed1-qh165"], loads=_steps(4.5, s.general_step), repetitions=1)
        gruns, gm = ctx.dataset(proto)
        rng = np.random.default_rng(ctx.seed + 13)
        loaded = np.where(gm > 0)[0]
        held = np.sort(rng.choice(loaded, max(1, int(round(0.2 * len(gm)))), replace=False))
        tr = [k for k in range(len(gruns)) if k not in held]
        gtrain = split_from("seed1-80/train", "efort_qh165", [gruns[k] for k in tr], gm[tr],
                            reference_mass=float(np.median(gm[tr])))
        gtest = Split("seed1-80/test", "efort_qh165", [gruns[k] for k in held], gm[held], gtrain.unloaded)
        gb = ctx.wanted(["ts", "fno", "physics_fno", "fada_fno_cnn"])
        gres = ctx.run([(n, gtrain, [gtest], ctx.net_settings(), "train") for n in gb])
    res.tables.append(Table(
        "seed1_generalisation", "Loads not trained on: 80 % of the loads 0-4.5 kg for training (seed 1 Fig. 13)",
        ["method", "held-out loads kg", "RMSE g", "max rel % (>= 0.5 kg)", "theirs: max rel %"],
        [[r["label"], ", ".join(f"{x:g}" for x in gtest.masses), _f(r["tests"][gtest.label]["metrics"]["rmse_g"], 1),
          _f(r["tests"][gtest.label]["metrics"]["max_rel_pct"]), published.SEED1_GENERALISATION.get(r["method"])]
         for r in gres],
        "Seed 1 states 4.24 % with error compensation and 7.25 % for the next best.",
        theirs=("theirs: max rel %",)))
    with part(res, "multirobot"):
        mb = ctx.wanted(["ts", "fno", "fcn", "ffnn", "pinn", "fada_fno_cnn", "physics_fno"])
        rows5, mres = [], {}
        for robot in PROTOCOLS["seed1-multirobot"].robots:
            rated = get_robot(robot).rated_payload
            loads = tuple(float(x) for x in np.round(np.linspace(0, rated, s.multirobot_steps + 1), 3))
            proto = replace(PROTOCOLS["seed1-multirobot"], robots=(robot,), loads=loads, repetitions=1)
            mr, mm = ctx.dataset(proto)
            even = [k for k in range(len(mr)) if k % 2 == 0]
            odd = [k for k in range(len(mr)) if k % 2 == 1]
            mtrain = split_from(f"seed1-multi-{robot}/train", robot, [mr[k] for k in even], mm[even],
                                reference_mass=float(np.median(mm[even])))
            mtest = Split(f"seed1-multi-{robot}/test", robot, [mr[k] for k in odd], mm[odd], mtrain.unloaded)
            rr = ctx.run([(n, mtrain, [mtest], ctx.net_settings(), "train") for n in mb])
            mres[robot] = _raw(rr)
            pub = published.SEED1_TABLE5[robot]
            for r in rr:
                p = pub.get(r["method"], (None,) * 4)
                rows5.append([robot, r["label"], _f(r["tests"][mtest.label]["metrics"]["max_rel_pct"]),
                              _f(r["identify_s"] * 1e3, 2), p[0], p[1], p[2], p[3]])
    th5 = ("theirs: max rel % before", "theirs: after compensation", "theirs: ms before", "theirs: ms after")
    res.tables.append(Table("seed1_table5", "Three more robots, loads 0 to rated (seed 1 Table 5)",
                            ["robot", "method", "max rel % (>= 0.5 kg)", "identify ms", *th5], rows5,
                            f"Trained on every other load of {s.multirobot_steps + 1} from 0 to the rated payload, "
                            "tested on the loads between. Seed 1's 'proposed model' row is FADA-FNO (+ CNN after "
                            "compensation).", theirs=th5))
    with part(res, "dynamic"):
        db = ctx.wanted(["ts", "fno", "fcn", "ffnn", "pinn", "fada_fno_cnn", "physics_fno"])
        proto = replace(PROTOCOLS["seed1-dynamic"], loads=tuple(s.dynamic_loads), repetitions=2)
        druns, dm = ctx.dataset(proto)
        rows6, dres = [], {}
        for sc in proto.scenarios:
            dtrain, dtest = _reps(druns, dm, f"seed1-dynamic-{sc.name}", "kuka_kr20", scenario=sc.name)
            rr = ctx.run([(n, dtrain, [dtest], ctx.net_settings(), "train") for n in db])
            dres[sc.name] = _raw(rr)
            for r in rr:
                rows6.append([sc.name, r["label"], _f(r["tests"][dtest.label]["metrics"]["max_rel_pct"]),
                              _f(r["tests"][dtest.label]["metrics"]["rmse_g"], 1),
                              published.SEED1_TABLE6[sc.name].get(r["method"])])
    res.tables.append(Table("seed1_table6", "Dynamic scenarios on the KR20 twin (seed 1 Table 6)",
                            ["scenario", "method", "max rel % (>= 0.5 kg)", "RMSE g", "theirs: max rel %"], rows6,
                            "Each scenario trained on its repetition 0 and tested on repetition 1 (polishing: a "
                            "contact load fluctuating +-2 kg at 1 Hz, which no method is told about).",
                            theirs=("theirs: max rel %",)))
    res.raw = {"qh165": _raw(results), "generalisation": _raw(gres), "multirobot": mres, "dynamic": dres}
    return res


# ---- the model-mismatch suite ---------------------------------------------------------------
def _member_job(args):
    member, maxiter, duration = args
    return run_member(member, duration=duration, maxiter=maxiter)


@suite("robust", "The model-mismatch suite: twins whose effects differ in form, every method, each calibrated "
                 "on the member's own reference run")
def robust(ctx: Context) -> SuiteResult:
    res = SuiteResult("robust")
    members = list(SUITE[:ctx.sizes.robust_members])
    with part(res, "data"):
        mruns = list(ctx.executor.map(_member_job, [(m, ctx.sizes.design_maxiter, 19.2 * ctx.sizes.duration_factor)
                                                          for m in members]))
    tests = [Split(f"robust/{mr.member.name}", mr.member.robot, mr.unknown, np.asarray(mr.masses), mr.unloaded,
                   mr.reference, mr.reference_mass) for mr in mruns]
    cl = ctx.wanted(list(CLASSICAL))
    nets = ctx.wanted(["physics_fno", "fno_ffnn", "ffnn"])
    with part(res, "methods"):
        results = []
        for t in tests:
            results += ctx.run([(n, t, [t], None, "own") for n in cl])
        ur5 = [t for t in tests if t.robot == "ur5"]
        net_res = []
        if ur5 and nets:
            train, _ = _seed2_splits(ctx)
            # a model on the pair's physics reads another robot through its payload regressor
            # (use_robot); a raw-signal network knows the UR5's signals only
            net_res = ctx.run([(n, train, tests if n in PHYSICS_MODELS else ur5, ctx.net_settings(), "own")
                               for n in nets])
    methods = [LABELS[n] for n in cl] + [r["label"] for r in net_res]
    cells = {t.label: _cells(results, net_res, t, cl) for t in tests}
    grid, rows = [], []
    for t in tests:
        rel = [None if c is None else c["metrics"]["max_rel_pct"] for c in cells[t.label]]
        grid.append([np.nan if c is None else c for c in rel])
        rows.append([t.label.split("/", 1)[1], t.robot] + [_f(c, 3) for c in rel])
    res.tables.append(Table("robust_members", "Largest relative error % of the unknown payloads, member by member",
                            ["member", "robot"] + methods, rows,
                            "Each member: unloaded, reference (40 % of rated) and four unknown payloads (10-75 % of "
                            "rated). TS / GP / PD calibrate on the member's reference; the networks were trained on "
                            "the default UR5 twin (seed2-ur5) and read each member through its calibration, "
                            "calibrated on its reference run too (read_known); physics_fno and PINN read every "
                            "member (another robot through its payload regressor), the raw-signal networks the UR5 "
                            "members only (blank elsewhere)."))
    summ = []
    for k, name in enumerate(methods):
        pool = [cells[t.label][k] for t in tests if cells[t.label][k] is not None]
        if not pool:
            continue
        est, std, tru = (np.concatenate([p[key] for p in pool]) for key in ("estimate", "std", "truth"))
        mt = load_metrics(est, std, tru)
        rel = (est - tru) / tru
        summ.append([name, len(pool), _f(np.max(np.abs(rel)) * 100, 3), _f(np.sqrt(np.mean(rel**2)) * 100, 3),
                     _f(mt["coverage_2std"] * 100, 0)])
    res.tables.append(Table("robust_summary", "Over the members", ["method", "members", "worst rel %", "RMS rel %",
                                                                    "coverage 2 std %"], summ,
                            "Coverage: share of estimates with |error| <= 2 stated std (95 % is honest)."))
    res.figures["robust_heatmap"] = ("Largest relative error per member and method (log colour)", figures.heatmap(
        [r[0] for r in rows], methods, grid, "model-mismatch suite", "max rel error %"))
    res.raw = {"members": [m.name for m in members], "classical": _raw(results), "networks": _raw(net_res)}
    return res


def _cells(results, net_res, t: Split, cl) -> list:
    out = []
    for n in cl:
        r = next(x for x in results if x["method"] == n and t.label in x["tests"])
        out.append(r["tests"][t.label])
    out += [r["tests"].get(t.label) for r in net_res]
    return out


# ---- the physical limit ---------------------------------------------------------------------
def _mass_bounds(split: Split, every: int) -> dict[float, float]:
    """The Cramer-Rao bound on the mass (kg) of every `every`-th loaded run of the split, by
    load: mass and COM from the difference with its unloaded run, the default twin's noise."""
    spec = get_robot(split.robot)
    noise, rho = twin_noise(TwinConfig().to_dict(), spec.dof)
    ks = [k for k in range(len(split.runs)) if split.masses[k] > 0][::every]
    return {float(split.masses[k]): float(np.sqrt(crlb_difference(
        spec, split.runs[k], noise, spec.torque_per_amp(), cols=[0, 1, 2, 3], unloaded=split.unloaded, ar1=rho)[0, 0]))
        for k in ks}


@suite("limit", "The Cramer-Rao bound on the mass per load for each protocol, and each method's RMSE as a "
                "multiple of it")
def limit(ctx: Context) -> SuiteResult:
    res = SuiteResult("limit")
    s = ctx.sizes
    with part(res, "data"):
        train2, test2 = _seed2_splits(ctx)
        runs, m = ctx.dataset(replace(PROTOCOLS["seed1-qh165"], loads=_steps(4.0, s.seed1_step), repetitions=2))
        train1, test1 = _reps(runs, m, "seed1-qh165", "efort_qh165")
    noise = float(np.max(twin_noise(TwinConfig().to_dict(), 1)[0]))
    rows, series, raw = [], {}, {}
    for label, train, test in (("seed2-ur5-unseen", train2, test2), ("seed1-qh165", train1, test1)):
        with part(res, f"bound {label}"):
            bound = _mass_bounds(test, s.crlb_every)
        b = float(np.median(list(bound.values())))
        built = ctx.wanted(["ts", "gp", "pd", "ffnn", "fno", "fno_ffnn", "physics_fno"])
        with part(res, f"methods {label}"):
            rr = ctx.run([(n, train, [test], ctx.net_settings(), "train") for n in built])
        for r in rr:
            mt = r["tests"][test.label]["metrics"]
            rows.append([label, r["label"], _f(b * 1e3, 3), _f(mt["rmse_g"], 2), _f(mt["rmse_g"] / (b * 1e3), 1)])
        series[label] = bound
        raw[label] = {"bound_kg": bound, "methods": _raw(rr)}
    res.tables.append(Table("limit", "Every method's RMSE against the Cramer-Rao bound on the mass",
                            ["protocol", "method", "bound g (median over loads)", "RMSE g", "RMSE / bound"], rows,
                            "The bound: mass and COM from the difference of a loaded and the unloaded run, white "
                            f"current noise of the default twin ({noise:.3g} A), friction terms as nuisance "
                            "parameters. Nothing unbiased does better on these runs; the twin's other effects "
                            "(gains, friction drift, tracking) are what the multiple above 1 measures."))
    res.figures["limit"] = ("The bound on the mass per load", figures.sweep(
        sorted(series["seed2-ur5-unseen"]), {k: [v[x] for x in sorted(v)] for k, v in series.items()
                                             if sorted(v) == sorted(series["seed2-ur5-unseen"])}
        or {"seed2-ur5-unseen": [series["seed2-ur5-unseen"][x] for x in sorted(series["seed2-ur5-unseen"])]},
        "load (kg)", "bound on the mass std (kg)", "Cramer-Rao bound", logy=True))
    err_rows = [r for r in rows if r[4] is not None]
    res.figures["limit_ratio"] = ("RMSE as a multiple of the bound", figures.bars(
        [f"{r[1]} ({r[0].split('-')[0]})" for r in err_rows], {"RMSE / bound": [r[4] for r in err_rows]},
        "RMSE / Cramer-Rao bound", "error against the physical limit", logy=True))
    res.raw = raw
    return res


# ---- real recordings ------------------------------------------------------------------------
def _pairs(labelled: list[tuple[Path, float]]) -> list[tuple[Path, Path, float]]:
    """Each loaded run with the unloaded run closest to it in length (its twin run)."""
    recs = {p: read_recording(p) for p, _ in labelled}
    dur = {p: float(r.t[-1] - r.t[0]) for p, r in recs.items()}
    empty = [p for p, m in labelled if m == 0]
    out = []
    for p, m in labelled:
        if m > 0 and empty:
            u = min(empty, key=lambda e: abs(dur[e] - dur[p]))
            out.append((u, p, m))
    return out


@suite("real", "Real recordings under --real-data DIR (labels.csv: file,mass_kg): calibration on one half of each "
               "loaded pair, identification on the other, both ways")
def real(ctx: Context) -> SuiteResult:
    res = SuiteResult("real")
    folder = ctx.real_data
    if folder is None or not (Path(folder) / "labels.csv").is_file():
        res.notes.append("skipped: no --real-data folder with a labels.csv (file,mass_kg) was given.")
        res.tables.append(Table("real", "Real recordings: cross-validated calibration", ["pair", "method"], [],
                                "skipped: no real recordings given."))
        return res
    labelled = [(p, m) for p, m, _ in read_labels(Path(folder))]
    robot = json.loads((Path(folder) / "robot.json").read_text())["robot"] if (Path(folder) / "robot.json").is_file() \
        else "ur10e"
    rows, cover, errs = [], {}, {}
    with part(res, "pairs"):
        for up, lp, mass in _pairs(labelled):
            u, lo = read_recording(up), read_recording(lp)
            halves = split_halves(u, lo)
            cals = [calibrate(robot, *halves[k], mass) for k in (0, 1)]
            for a, b, name in ((0, 1, "second half, calibrated on the first"),
                               (1, 0, "first half, calibrated on the second")):
                for n in [x for x in CLASSICAL if x != "gp" and (ctx.methods is None or x in ctx.methods)]:
                    e = METHODS[n](robot, calibration=cals[a]).fit(halves[b][1], halves[b][0])
                    ok = abs(e.mass_ - mass) <= 2 * e.mass_std_
                    cover.setdefault(n, []).append(ok)
                    errs.setdefault(n, []).append(e.mass_ / mass - 1)
                    rows.append([f"{lp.name} / {up.name}", name, LABELS[n], _f(mass, 3), _f(e.mass_, 4),
                                 _f((e.mass_ / mass - 1) * 100, 2), _f(e.mass_std_, 4), "yes" if ok else "no"])
    res.tables.append(Table("real", f"Real recordings ({robot}): cross-validated calibration",
                            ["pair", "identified on", "method", "true kg", "estimate kg", "error %", "std kg",
                             "within 2 std"], rows,
                            "The pair aligned and cut in two halves in time; each half's calibration identifies the "
                            "other half's payload."))
    res.tables.append(Table("real_summary", "Coverage on the real cross-validation",
                            ["method", "n", "RMS error %", "coverage 2 std %"],
                            [[LABELS[k], len(v), _f(np.sqrt(np.mean(np.square(errs[k]))) * 100, 2),
                              _f(np.mean(v) * 100, 0)] for k, v in cover.items()]))
    return res


# ---- the demo -------------------------------------------------------------------------------
@suite("demo", "The main job: a small UR5 dataset on the twin, TS calibrated on a 2 kg run, the default network "
               "trained on 9 loads, both on unseen loads against the Cramer-Rao bound")
def demo(ctx: Context) -> SuiteResult:
    res = SuiteResult("demo")
    with part(res, "data"):
        train, test = _seed2_splits(ctx)
    with part(res, "methods"):
        results = ctx.run([(n, train, [test], ctx.net_settings(), "train") for n in ("ts", DEFAULT_MODEL)])
    with part(res, "bound"):
        bound = float(np.median(list(_mass_bounds(test, ctx.sizes.crlb_every).values())))
    rows = []
    for r in results:
        mt = r["tests"][test.label]["metrics"]
        rows.append([r["label"], _f(mt["rmse_g"], 2), _f(mt["max_rel_pct"], 3), _f(mt["coverage_2std"] * 100, 0),
                     _f(r["identify_s"] * 1e3, 2), _graph_cells(r, None)[0], _f(mt["rmse_g"] / (bound * 1e3), 1),
                     _f(r["train_s"], 1)])
    res.tables.append(Table("demo", f"{len(test.runs)} unseen loads 0-4 kg on the UR5 twin",
                            ["method", "RMSE g", "max rel % (>= 0.5 kg)", "coverage 2 std %", "latency ms",
                             "ONNX ms a window", "RMSE / CRLB", "train s"], rows,
                            f"Cramer-Rao bound on the mass: {bound * 1e3:.2f} g (median over loads). Latency: one "
                            "identification of one run (predict, with its drive check and std); ONNX: one window "
                            "of it in the graph payloadid export writes, ONNX Runtime on one thread."))
    res.figures["demo"] = ("Predicted against true load", figures.predicted_vs_true(results, test.label,
                                                                                    "demo: unseen loads, UR5 twin"))
    if any(r.get("history") for r in results):
        res.figures["demo_loss"] = ("Loss curves", figures.loss_curves(results, f"training {DEFAULT_MODEL}"))
    res.raw = {"methods": _raw(results), "bound_kg": bound}
    return res
