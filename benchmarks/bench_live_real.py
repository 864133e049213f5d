"""The monitor's estimators on the real UR10e: the loaded log of the shared pair (2.805 kg)
streamed one block at a time, with the catalog's drive figures, and calibrated on one half
of the pair with the other half streamed (the only loaded run there is; as the offline
real-data check in bench_identify.py does).

    .venv/bin/python benchmarks/bench_live_real.py [--data ../shared/data/ur10e]

- window: the window's least squares (2 s, hop 0.5 s) on a baseline fitted on the unloaded
  log of the same day (any motion would do);
- ts: TS on the 4 s window against the matching part of that unloaded log (the same
  trajectory).

Every estimate counts: median mass, RMS and worst relative error, coverage of the stated
2 std, median std, the share of hops that gave an estimate, the time of an estimate.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from payloadid.identification import calibrate
from payloadid.live import Baseline, MonitorConfig, OnlineEstimator
from payloadid.live.cycle import TsCycleEstimator
from payloadid.recording import read_recording
from payloadid.recording.sources import RecordingSource
from payloadid.robots import get_robot
from payloadid.signal import split_halves

MASS = 2.805  # kg, the data's README


def run(est, rec) -> dict:
    masses, stds, times = [], [], []
    for b in RecordingSource(rec, block=10).blocks():
        t0 = time.perf_counter()
        got = est.push(b)
        if got:
            times.append(time.perf_counter() - t0)
        for e in got:
            masses.append(e.mass_kg)
            stds.append(e.mass_std_kg)
    m, s = np.array(masses), np.array(stds)
    err = (m - MASS) / MASS
    hops = np.floor((rec.t[-1] - rec.t[0] - est.window_s) / est.hop_s) + 1  # hops from the first full window on
    return {"estimates": m.size, "median_kg": float(np.median(m)), "rms_rel": float(np.sqrt(np.mean(err**2))),
            "worst_rel": float(np.max(np.abs(err))), "coverage": float(np.mean(np.abs(m - MASS) <= 2 * s)),
            "median_std_kg": float(np.median(s)), "hops_with_estimate": m.size / hops,
            "estimate_ms": float(np.median(times) * 1e3)}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "data" / "ur10e")
    a = ap.parse_args()
    spec = get_robot("ur10e")
    u = read_recording(a.data / "ur-20_02_19_14harm50sec.csv")
    lo = read_recording(a.data / "ur-20_02_19_14harm50secLoad.csv")
    rate = float(1.0 / np.percentile(np.diff(lo.t), 10))  # as the monitor tells a stream's rate
    cfg = MonitorConfig()
    halves = split_halves(u, lo)
    cases = [("catalog", None, lo, "the whole loaded log")]
    cases += [(f"calibrated on half {k + 1}", calibrate(spec, *halves[k], MASS), halves[1 - k][1],
               f"half {2 - k} of the loaded log") for k in (0, 1)]
    print(f"real UR10e, {Path(lo.meta.get('source', '')).name} ({lo.t[-1] - lo.t[0]:.0f} s at {rate:.0f} Hz), "
          f"{MASS} kg; the window's least squares on a baseline fitted on the unloaded log, TS against it")
    print("gains                 streamed                method  window  estimates  median kg  RMS rel  worst rel  "
          "cover 2 std  median std kg  hops with one  ms")
    for gains, cal, rec, what in cases:
        ests = {"window": OnlineEstimator(spec, Baseline.fit(spec, u, calibration=cal), cfg.window_s, cfg.hop_s,
                                          rate=rate),
                "ts": TsCycleEstimator(spec, u, cfg.hop_s, rate, cfg.window_s, calibration=cal)}
        for name, est in ests.items():
            r = run(est, rec)
            print(f"{gains:21s} {what:23s} {name:7s} {est.window_s:5.1f} s {r['estimates']:9d}  {r['median_kg']:9.3f}  "
                  f"{r['rms_rel']:7.2%}  {r['worst_rel']:9.2%}  {r['coverage']:11.1%}  {r['median_std_kg']:13.3f}  "
                  f"{r['hops_with_estimate']:13.0%}  {r['estimate_ms']:4.0f}")


if __name__ == "__main__":
    main()
