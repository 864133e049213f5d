"""Latency of each network's ONNX graph at its default size: one window (batch 1) on one
thread, and windows a second on two threads in batches, in ONNX Runtime and PyTorch.

The networks are untrained (their speed does not depend on their weights), so this runs in
a minute and can be run on two versions of the code one after the other; the trained
models' latencies, with their accuracy and their ratio to TS, are bench_neural.py's. A
network with a forward_export (the graph export_onnx writes) is also timed as its plain
forward, the forms in turns within the run, and the ratio printed; physics_fno also as a
checkpoint from before `pool_all` builds it (its least squares on every sample).

    .venv/bin/python benchmarks/bench_onnx.py [--models physics_fno,fno,fno_ffnn,ffnn,fcn] [--window 512] [--batch 256]
    .venv/bin/python benchmarks/bench_onnx.py --parts   # physics_fno's exported graph part by part
    .venv/bin/python benchmarks/bench_onnx.py --models physics_fno --sizes 32x16x4,16x16x4   # width x modes x layers
    .venv/bin/python benchmarks/bench_onnx.py --checkpoints a.pt,b.pt --run RUN [--rounds 7]   # trained models, in turns
    .venv/bin/python benchmarks/bench_onnx.py --checkpoints a.pt,before.onnx --run RUN   # a.pt exported now, against a graph exported before
    .venv/bin/python benchmarks/bench_onnx.py --checkpoints a.pt --run RUN --run-outputs   # the graph's run outputs
"""

from __future__ import annotations

import argparse
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import torch

from payloadid.identification import TorqueSolution
from payloadid.neural import ESTIMATORS, MODELS, build_model
from payloadid.neural.data import Normaliser
from payloadid.neural.estimator import ExportedNetwork
from payloadid.robots import get_robot

# channels a window has: physics channels (12 a joint) or seed 2's nine signals on six joints
CHANNELS = {"physics_fno": 72, "pinn": 72}
DEFAULT_CHANNELS = 54


class Part(torch.nn.Module):
    """fn(x) of the network's parts, as a module to export."""

    def __init__(self, net, fn):
        super().__init__()
        self.net, self.fn = net, fn

    def forward(self, x):
        return self.fn(x)


def per_call(fn, reps: int) -> float:
    """Median seconds a call over reps calls, after 5 to warm up."""
    for _ in range(5):
        fn()
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def session(path, threads: int) -> ort.InferenceSession:
    so = ort.SessionOptions()
    so.intra_op_num_threads, so.inter_op_num_threads = threads, 1
    return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])


def network(name: str, window: int, size: dict | None = None, **override):
    """An untrained network as training builds it: its size (width, modes, layers; None: the
    defaults) and the settings training gives it besides (physics_fno: the FNO's pooling)."""
    est = ESTIMATORS[name](window=window, **(size or {}))  # every model has its estimator
    extra = est._model_extra(Normaliser(0.0, 1.0))
    return build_model(name, channels=CHANNELS.get(name, DEFAULT_CHANNELS), length=window, **est._model_settings(),
                       **{**extra, **override}).eval(), extra


def measure(name: str, window: int, batch: int, rounds: int = 7, sizes=(None,)) -> list[dict]:
    """One row a form of the network (the exported one, and its plain forward where they
    differ; with several sizes, the exported one of each), timed in turns: each figure the
    median over `rounds` rounds."""
    torch.manual_seed(0)
    channels = CHANNELS.get(name, DEFAULT_CHANNELS)
    forms = {}
    for size in sizes:
        net, extra = network(name, window, size)
        key = "export" if size is None else "x".join(str(size[k]) for k in ("width", "modes", "layers"))
        forms[key] = ExportedNetwork(net).eval()  # eval: export puts back the mode it found, recursively
    if sizes == (None,) and hasattr(net, "forward_export"):
        forms["forward"] = Part(net, net.forward).eval()  # its own forward, as training runs it
    if sizes == (None,) and extra.get("pool_all"):  # the exported graph of a checkpoint from before pool_all
        forms["every"] = ExportedNetwork(network(name, window, pool_all=False)[0]).eval()
    x = torch.randn(1, channels, window)
    xi = x.numpy()
    big = np.repeat(xi, batch, axis=0)
    rows, paths = {}, {}
    with tempfile.TemporaryDirectory() as d:
        for form, mod in forms.items():
            p = paths[form] = Path(d) / f"{form}.onnx"
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                torch.onnx.export(mod, (x,), str(p), input_names=["x"], dynamic_axes={"x": {0: "batch"}},
                                  dynamo=False)
            with torch.no_grad():
                parity = float(np.abs(session(p, 1).run(None, {"x": xi})[0] - mod(x).numpy()).max())
            rows[form] = {"model": name, "form": form, "channels": channels, "parity": parity, "one": [], "two": [],
                          "torch": [], "nodes": sum(n.op_type != "Constant" for n in onnx.load(str(p)).graph.node)}
        torch.set_num_threads(1)
        # in turns, a fresh session each round: the machine's drift falls on every form alike, and
        # one session's latency can sit 1.5x from the next one's (where its buffers fall)
        for _ in range(rounds):
            for form, mod in forms.items():
                r, one, two = rows[form], session(paths[form], 1), session(paths[form], 2)
                r["one"].append(per_call(lambda: one.run(None, {"x": xi}), 100))
                r["two"].append(per_call(lambda: two.run(None, {"x": big}), 3))
                with torch.no_grad():
                    r["torch"].append(per_call(lambda: mod(x), 40))
    out = []
    for r in rows.values():
        out.append({**{k: v for k, v in r.items() if k not in ("one", "two", "torch")},
                    "onnx_ms": float(np.median(r["one"])) * 1e3, "torch_ms": float(np.median(r["torch"])) * 1e3,
                    "onnx_per_s_2": batch / float(np.median(r["two"]))})
    return out


def parts(window: int, rounds: int = 11) -> list[tuple[str, float]]:
    """physics_fno's exported form part by part, each exported alone: one window on one
    thread, the parts in turns, a fresh session each round (median of `rounds`), less a graph
    that does nothing (a run's own cost)."""
    torch.manual_seed(0)
    net = network("physics_fno", window)[0]
    x = torch.randn(1, 72, window)
    xa = net._average(x).detach() if net.pool_all else x  # what the least squares and the spread read
    xs = net.export_channels(xa).detach()
    rows = "averaged window" if net.pool_all else "every sample"
    todo = [("a graph that does nothing", lambda v: v[:, :1, :1] * 2, x),
            *([("average pool (every sample, once)", net._average, x)] if net.pool_all else []),
            (f"spread (on {rows})", net.export_channels, xa),
            (f"least squares (float64, {rows})", net.least_squares_mass_centred, xa),
            ("FNO and head (on the averaged window)", lambda v: net.head(net.trunk.forward_time_major(v)), xs)]
    times = [[] for _ in todo]
    with tempfile.TemporaryDirectory() as d:
        paths = []
        for k, (_, fn, inp) in enumerate(todo):
            paths.append(Path(d) / f"part{k}.onnx")
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                torch.onnx.export(Part(net, fn).eval(), (inp,), str(paths[k]), input_names=["x"], dynamo=False)
        for _ in range(rounds):
            for k, (_, _, inp) in enumerate(todo):
                one, xi = session(paths[k], 1), inp.numpy()
                times[k].append(per_call(lambda: one.run(None, {"x": xi}), 200))
    med = [float(np.median(t)) for t in times]
    return [(label, m if k == 0 else m - med[0]) for k, ((label, _, _), m) in enumerate(zip(todo, med))]


def checkpoints(paths: list[str], run: str, batch: int, rounds: int = 7) -> list[dict]:
    """Trained models (payloadid train), each exported as `payloadid export` writes it and
    timed on the first window of `run` (a recording of their trajectory), in turns, a fresh
    session each round: one window on one thread and windows a second on two. A path ending in
    .onnx is a graph already exported (by another version of the code, say), timed as it is on
    the window of the checkpoint before it in the list."""
    import importlib

    from payloadid.neural.estimator import NeuralEstimator
    from payloadid.recording import read_recording

    importlib.import_module("payloadid.neural.physics")  # physics_fno registers itself
    rec = read_recording(run)
    given = [p.endswith(".onnx") for p in paths]  # graphs exported before, timed as they are
    if given[0]:
        raise SystemExit("--checkpoints: the first must be a checkpoint (.pt), whose windows the graphs read")
    ests = []
    for p, g in zip(paths, given):
        ests.append(ests[-1] if g else NeuralEstimator.load(p))
    with tempfile.TemporaryDirectory() as d:
        onnx_paths = [Path(p) if g else Path(d) / f"m{k}.onnx" for k, (p, g) in enumerate(zip(paths, given))]
        for g, est, o in zip(given, ests, onnx_paths):
            if not g:
                est.export_onnx(o)
        xs = [np.ascontiguousarray(est._run_windows(rec)[:1], dtype=np.float32) for est in ests]
        nodes = [sum(n.op_type != "Constant" for n in onnx.load(str(o)).graph.node) for o in onnx_paths]
        # TS (nominal gains) on the same recording against the first model's unloaded run (the
        # training set's, where it keeps one), in the same turns
        first = ests[0]
        unloaded = first.unloaded_recording() if hasattr(first, "unloaded_recording") else None
        ts = (lambda: TorqueSolution(get_robot(first.robot_)).fit(rec, unloaded)) if unloaded is not None else None
        one_t, two_t, ts_t = [[] for _ in paths], [[] for _ in paths], []
        for _ in range(rounds):
            for k, (o, x) in enumerate(zip(onnx_paths, xs)):
                one, two, big = session(o, 1), session(o, 2), np.repeat(x, batch, axis=0)
                one_t[k].append(per_call(lambda: one.run(None, {"x": x}), 200))
                two_t[k].append(per_call(lambda: two.run(None, {"x": big}), 3))
            if ts is not None:
                ts_t.append(per_call(ts, 3))
    ts_ms = float(np.median(ts_t)) * 1e3 if ts_t else float("nan")
    return [{"file": p, "nodes": m, "onnx_ms": float(np.median(a)) * 1e3, "best_ms": float(np.min(a)) * 1e3,
             "onnx_per_s_2": batch / float(np.median(b)), "ts_ms": ts_ms}
            for p, m, a, b in zip(paths, nodes, one_t, two_t)]


def run_outputs(paths: list[str], run: str, rounds: int = 7) -> list[dict]:
    """Each trained model exported as `payloadid export` writes it and with --run-outputs, timed
    in turns (a fresh session each round, one thread): one window in each graph (in the
    second also asked for mass and mass_std alone), and the run's windows (graph_input) in
    one batch in the second; run_mass against predict's mass
    of the run, and the windows' mean against it."""
    import importlib

    from payloadid.neural.estimator import NeuralEstimator
    from payloadid.recording import read_recording

    importlib.import_module("payloadid.neural.physics")  # physics_fno registers itself
    rec = read_recording(run)
    out = []
    with tempfile.TemporaryDirectory() as d:
        for k, p in enumerate(paths):
            est = NeuralEstimator.load(p)
            plain, full = Path(d) / f"w{k}.onnx", Path(d) / f"r{k}.onnx"
            est.export_onnx(plain)
            est.export_onnx(full, run_outputs=True)
            x = est.graph_input(rec)
            mass, _, run_mass, _ = session(full, 1).run(None, {"x": x})
            want = est.predict([rec])[0]["mass_kg"]
            t = {"window": [], "window, run outputs": [], "asked": [], "batch": []}
            for _ in range(rounds):
                a, b = session(plain, 1), session(full, 1)
                t["window"].append(per_call(lambda: a.run(None, {"x": x[:1]}), 200))
                t["window, run outputs"].append(per_call(lambda: b.run(None, {"x": x[:1]}), 200))
                # the run graph asked for the windows' outputs alone: whether ONNX Runtime skips the rest
                t["asked"].append(per_call(lambda: b.run(["mass", "mass_std"], {"x": x[:1]}), 200))
                t["batch"].append(per_call(lambda: b.run(None, {"x": x}), 20))
            out.append({"file": p, "windows": int(x.shape[0]), "run_vs_predict_kg": abs(float(run_mass[0]) - want),
                        "mean_vs_predict_kg": abs(float(mass.mean()) - want),
                        **{k: float(np.median(v)) * 1e3 for k, v in t.items()}})
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default="physics_fno,fno,fno_ffnn,ffnn,fcn")
    ap.add_argument("--window", type=int, default=512)
    ap.add_argument("--batch", type=int, default=256, help="windows a batch for the two-core throughput")
    ap.add_argument("--parts", action="store_true", help="only physics_fno's exported form, part by part")
    ap.add_argument("--checkpoints", default="", help="trained models to time in turns (comma-separated)")
    ap.add_argument("--run", default=None, help="with --checkpoints: a recording of their trajectory")
    ap.add_argument("--run-outputs", action="store_true",
                    help="with --checkpoints: their graphs with and without the run outputs (export --run-outputs)")
    ap.add_argument("--sizes", default="", help="sizes to time in turns, as width x modes x layers: 32x16x4,16x16x4")
    ap.add_argument("--rounds", type=int, default=7, help="with --checkpoints: rounds in turns (each a fresh session)")
    a = ap.parse_args(argv)
    if a.parts:
        for label, t in parts(a.window):
            print(f"{label:40s} {t * 1e6:7.1f} us", flush=True)
        return
    if a.checkpoints:
        if not a.run:
            raise SystemExit("--checkpoints needs --run, a recording of the models' trajectory")
        if a.run_outputs:
            for r in run_outputs([p for p in a.checkpoints.split(",") if p], a.run):
                print(f"{r['file']}: one window {r['window']:.3f} ms, with the run outputs "
                      f"{r['window, run outputs']:.3f} ms ({r['window, run outputs'] / r['window']:.2f}x, in turns in "
                      f"this run; asked for mass and mass_std alone {r['asked']:.3f} ms); the run's {r['windows']} "
                      f"windows in one batch {r['batch']:.3f} "
                      f"ms; |run_mass - predict| {r['run_vs_predict_kg'] * 1e3:.4f} g, |windows' mean - predict| "
                      f"{r['mean_vs_predict_kg'] * 1e3:.4f} g")
            return
        rows = checkpoints([p for p in a.checkpoints.split(",") if p], a.run, a.batch, a.rounds)
        print(f"{'checkpoint or graph':40s} {'nodes':>6s} {'onnx ms':>8s} {'best ms':>8s} {'onnx/s 2 cores':>15s} "
              f"{'TS ms':>7s} {'TS/onnx':>8s}")
        for r in rows:
            print(f"{r['file']:40s} {r['nodes']:6d} {r['onnx_ms']:8.3f} {r['best_ms']:8.3f} {r['onnx_per_s_2']:15.0f} "
                  f"{r['ts_ms']:7.1f} {r['ts_ms'] / r['onnx_ms']:8.0f}")
        for r in rows[1:]:
            print(f"{r['file']} against {rows[0]['file']}, in turns in this run: one window takes "
                  f"{r['onnx_ms'] / rows[0]['onnx_ms']:.2f}x the time (fastest rounds "
                  f"{r['best_ms'] / rows[0]['best_ms']:.2f}x), windows a second "
                  f"{r['onnx_per_s_2'] / rows[0]['onnx_per_s_2']:.2f}x as many")
        return
    names = [m for m in a.models.split(",") if m]
    unknown = [m for m in names if m not in MODELS]
    if unknown:
        raise SystemExit(f"unknown model(s) {', '.join(unknown)}; known: {', '.join(sorted(MODELS))}")
    print(f"{'model':12s} {'form':8s} {'channels':>8s} {'nodes':>6s} {'onnx ms':>8s} {'torch ms':>9s} "
          f"{'onnx/s 2 cores':>15s} {'|onnx - torch|':>15s}")
    for name in names:
        sizes = tuple(dict(zip(("width", "modes", "layers"), map(int, z.split("x"))))
                      for z in a.sizes.split(",") if z) or (None,)
        rows = measure(name, a.window, a.batch, sizes=sizes)
        for r in rows:
            print(f"{r['model']:12s} {r['form']:8s} {r['channels']:8d} {r['nodes']:6d} {r['onnx_ms']:8.3f} "
                  f"{r['torch_ms']:9.3f} {r['onnx_per_s_2']:15.0f} {r['parity']:15.1e}", flush=True)
        by_form = {r["form"]: r for r in rows}
        if "export" not in by_form:
            continue
        e = by_form["export"]
        for form, label in (("forward", "forward_export against forward"),
                            ("every", "the export against a checkpoint's from before pool_all")):
            if form in by_form:
                f = by_form[form]
                print(f"{name}: {label}, in turns in this run: one window {f['onnx_ms'] / e['onnx_ms']:.2f}x faster, "
                      f"windows a second {e['onnx_per_s_2'] / f['onnx_per_s_2']:.2f}x, "
                      f"PyTorch {f['torch_ms'] / e['torch_ms']:.2f}x", flush=True)


if __name__ == "__main__":
    main()
