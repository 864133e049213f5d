"""Latency of each network's ONNX graph at its default size: one window (batch 1) on one
thread, and windows a second on two threads in batches of 256, in ONNX Runtime and PyTorch.

The networks are untrained (their speed does not depend on their weights), so this runs in
a minute and can be run on two versions of the code one after the other; the trained
models' latencies, with their accuracy and their ratio to TS, are bench_neural.py's.

    .venv/bin/python benchmarks/bench_onnx.py [--models physics_fno,fno,fno_ffnn,ffnn,fcn] [--window 512]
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

from payloadid.neural import ESTIMATORS, MODELS, build_model
from payloadid.neural.data import Normaliser

# channels a window has: physics channels (12 a joint) or seed 2's nine signals on six joints
CHANNELS = {"physics_fno": 72, "pinn": 72}
DEFAULT_CHANNELS = 54


def per_call(fn, reps: int) -> float:
    """Median seconds a call over reps calls, after 20 to warm up."""
    for _ in range(20):
        fn()
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def measure(name: str, window: int) -> dict:
    torch.manual_seed(0)
    channels = CHANNELS.get(name, DEFAULT_CHANNELS)
    # the settings training gives a new network besides its size (physics_fno: the FNO's pooling)
    extra = ESTIMATORS[name](window=window)._model_extra(Normaliser(0.0, 1.0)) if name in ESTIMATORS else {}
    net = build_model(name, channels=channels, length=window, **extra).eval()
    x = torch.randn(1, channels, window)
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "m.onnx"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            torch.onnx.export(net, (x,), str(p), input_names=["x"], dynamic_axes={"x": {0: "batch"}}, dynamo=False)
        nodes = sum(n.op_type != "Constant" for n in onnx.load(str(p)).graph.node)

        def session(threads):
            so = ort.SessionOptions()
            so.intra_op_num_threads, so.inter_op_num_threads = threads, 1
            return ort.InferenceSession(str(p), so, providers=["CPUExecutionProvider"])

        one, two = session(1), session(2)
        xi = x.numpy()
        big = np.repeat(xi, 256, axis=0)
        onnx_one = per_call(lambda: one.run(None, {"x": xi}), 500)
        throughput = big.shape[0] / per_call(lambda: two.run(None, {"x": big}), 10)
        with torch.no_grad():
            parity = float(np.abs(one.run(None, {"x": xi})[0] - net(x).numpy()).max())
    torch.set_num_threads(1)
    with torch.no_grad():
        torch_one = per_call(lambda: net(x), 200)
    return {"model": name, "channels": channels, "nodes": nodes, "onnx_ms": onnx_one * 1e3,
            "torch_ms": torch_one * 1e3, "onnx_per_s_2": throughput, "parity": parity}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default="physics_fno,fno,fno_ffnn,ffnn,fcn")
    ap.add_argument("--window", type=int, default=512)
    a = ap.parse_args(argv)
    names = [m for m in a.models.split(",") if m]
    unknown = [m for m in names if m not in MODELS]
    if unknown:
        raise SystemExit(f"unknown model(s) {', '.join(unknown)}; known: {', '.join(sorted(MODELS))}")
    print(f"{'model':12s} {'channels':>8s} {'nodes':>6s} {'onnx ms':>8s} {'torch ms':>9s} {'onnx/s 2 cores':>15s} "
          f"{'|onnx - torch|':>15s}")
    for name in names:
        r = measure(name, a.window)
        print(f"{r['model']:12s} {r['channels']:8d} {r['nodes']:6d} {r['onnx_ms']:8.3f} {r['torch_ms']:9.3f} "
              f"{r['onnx_per_s_2']:15.0f} {r['parity']:15.1e}", flush=True)


if __name__ == "__main__":
    main()
