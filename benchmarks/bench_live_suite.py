"""The online estimator on the model-mismatch suite: twins whose effects differ in form
(payloadid.sim.suite), none of them the one the monitor was developed on.

    .venv/bin/python benchmarks/bench_live_suite.py [--method window|ts] [--members N] [--workers 2] [--json out.json]

Per member: the baseline is fitted on the unloaded run, with the gains calibrated on the
reference-mass run (payloadid calibrate) and without (the catalog's drive figures); then
each of the four unknown payloads (constant along its run) is streamed through the
estimator with the monitor's defaults (window 2 s, hop 0.5 s). Every estimate counts:
relative mass error, coverage of the stated std (share with |error| <= 2 std), and the
change detector's events on a payload that never changes (a false alarm each).

--method ts: TS on the window (live.cycle, `monitor --method ts`; window 4 s) against the
matching part of the member's unloaded run, with the calibration or the nominal gains, in
place of the baseline's least squares.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from payloadid.identification import calibrate
from payloadid.live import Baseline, ChangeDetector, DetectorConfig, MonitorConfig, OnlineEstimator
from payloadid.live.cycle import TsCycleEstimator
from payloadid.recording.sources import RecordingSource
from payloadid.robots import get_robot
from payloadid.sim.suite import SUITE, run_member


def member_result(job) -> dict:
    idx, drift, method = job
    m = SUITE[idx]
    runs = run_member(m)
    spec = get_robot(m.robot)
    cfg = MonitorConfig(friction_drift=drift)
    out = {"member": m.name, "robot": m.robot}
    cal = calibrate(m.robot, runs.unloaded, runs.reference, runs.reference_mass)
    for label, c in (("calibrated", cal), ("nominal gains", None)):
        base = Baseline.fit(spec, runs.unloaded, calibration=c) if method == "window" else None
        err, std, alarms, t_fit = [], [], 0, []
        for rec, mass in zip(runs.unknown, runs.masses):
            if method == "ts":
                est = TsCycleEstimator(spec, runs.unloaded, cfg.hop_s, rec.rate, cfg.window_s, calibration=c)
            else:
                est = OnlineEstimator(spec, base, cfg.window_s, cfg.hop_s, friction_drift=cfg.friction_drift)
            det = ChangeDetector(DetectorConfig(cfg.k, cfg.hold_s, 0.02 * spec.rated_payload))
            for b in RecordingSource(rec, block=25).blocks():
                t0 = time.perf_counter()
                got = est.push(b)
                if got:
                    t_fit.append(time.perf_counter() - t0)
                for e in got:
                    err.append((e.mass_kg - mass) / mass)
                    std.append(e.mass_std_kg / mass)
                    alarms += sum(ev["type"] in ("pick", "drop") for ev in det.update(e))
        err, std = np.array(err), np.array(std)
        out[label] = {"estimates": int(err.size), "rms_rel": float(np.sqrt(np.mean(err**2))),
                      "worst_rel": float(np.max(np.abs(err))), "coverage": float(np.mean(np.abs(err) <= 2 * std)),
                      "median_std_rel": float(np.median(std)), "false_alarms": int(alarms),
                      "estimate_ms_p50": float(np.median(t_fit) * 1e3)}
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--members", type=int, default=len(SUITE))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--drift", type=float, default=MonitorConfig.friction_drift,
                    help="prior std of the friction change per joint, a fraction of the baseline's (0: none)")
    ap.add_argument("--method", choices=("window", "ts"), default="window")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    t0 = time.time()
    with ProcessPoolExecutor(a.workers) as ex:
        rows = list(ex.map(member_result, [(i, a.drift, a.method) for i in range(min(a.members, len(SUITE)))]))
    print(f"method {a.method}" + (f", friction drift prior: {a.drift:g}" if a.method == "window" else ""))
    for label in ("calibrated", "nominal gains"):
        print(f"\n{label}: member, estimates, RMS and worst relative mass error, coverage of 2 std, "
              "median std, false alarms, time of an estimate (median)")
        for r in rows:
            x = r[label]
            print(f"  {r['member']:28s} {x['estimates']:4d}  {x['rms_rel']:7.2%} {x['worst_rel']:7.2%}  "
                  f"{x['coverage']:6.1%}  {x['median_std_rel']:6.2%}  {x['false_alarms']}  {x['estimate_ms_p50']:5.1f} ms")
        cov = np.mean([r[label]["coverage"] for r in rows])
        n = sum(r[label]["estimates"] for r in rows)
        pooled = sum(r[label]["coverage"] * r[label]["estimates"] for r in rows) / n
        print(f"  pooled over {n} estimates: coverage {pooled:.1%} (mean of members {cov:.1%}); worst member "
              f"coverage {min(r[label]['coverage'] for r in rows):.1%}; false alarms "
              f"{sum(r[label]['false_alarms'] for r in rows)}")
    print(f"\n{len(rows)} members in {time.time() - t0:.0f} s")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
