"""The monitor's cost: per-sample cost and per-estimate latency at 125 Hz, and how many
robot streams one process sustains on one core.

    .venv/bin/python benchmarks/bench_live.py [--seconds 30] [--streams 100] [--json out.json]

A UR5 twin replay (every default effect; a 2 kg part picked and dropped) is fed to the
online estimator one sample at a time, as the RTDE source delivers them. Each push is
timed: the pushes that complete an estimate give the per-estimate latency, all pushes
together the cost per sample. Then `--streams` estimators are fed round-robin in one
process, each from another point of the recording (so that their estimates fall on
different ticks, as unsynchronised robots' do), paced at 125 Hz each: the run reports the
share of wall time used, how far behind the schedule the loop fell (a lag the monitor's
reader queue absorbs without a drop while it stays bounded) and the streams one core
would sustain at the single stream's cost (ratio of the period to the cost).
Then the dashboard's cost: its state's per-sample cost and one page update with ten
minutes of estimates.

With --network, the monitor's estimator for a trained network (`monitor --model`): each
network of NETWORKS at its default size (payloadid.neural.TrainConfig) is trained for a
few epochs on twin runs of the replay's trajectory (0-3 kg; q, qd and current, what a stream
carries; what it learned does not
matter for the time), and the replay is pushed through it one sample at a time: the
per-estimate latency, and the mass over the windows wholly inside the loaded segment.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from payloadid.dynamics import Dynamics
from payloadid.excitation import ExcitationConfig, design_excitation
from payloadid.live import Baseline, OnlineEstimator
from payloadid.live.dashboard import DashboardState
from payloadid.live.network import NetworkEstimator
from payloadid.neural import ESTIMATORS, TrainConfig
from payloadid.recording.sources import Block
from payloadid.robots import get_robot
from payloadid.sim import Twin, TwinConfig, payload_link
from payloadid.sim.scenarios import payload_changes


NETWORKS = ("physics_fno", "fno_ffnn")


def replay(seconds: float):
    spec = get_robot("ur5")
    traj = design_excitation(Dynamics(spec), ExcitationConfig(maxiter=5, duration=seconds, periods=2)).trajectory
    twin = Twin(spec, TwinConfig(), seed=11)
    unloaded = twin.run(traj, None, run=0)
    part = payload_link(2.0, (0.0, 0.02, 0.06))
    runs = [twin.run(traj, None, run=1), twin.run(traj, part, run=1), twin.run(traj, None, run=1)]
    rec = payload_changes(runs, [0.0, seconds / 3, 2 * seconds / 3], [None, part, None])
    return spec, Baseline.fit(spec, unloaded), rec, (twin, traj)


def network_latency(spec, rec, twin, traj, seconds: float, epochs: int = 3) -> dict:
    masses = [0.0, 1.0, 2.0, 3.0]
    train = [twin.run(traj, None if m == 0 else payload_link(m, (0.0, 0.02, 0.06)), run=2 + k)
             for k, m in enumerate(masses)]
    hop = TrainConfig().predict_hop
    out = {}
    for name in NETWORKS:
        t0 = time.perf_counter()
        model = ESTIMATORS[name](robot=spec.name, epochs=epochs, signals="3").fit(train, masses)  # what a stream carries
        fit_s = time.perf_counter() - t0
        est = NetworkEstimator(spec, model, 0.5, rec.rate)
        lat, inside = [], []
        for b in blocks(rec):
            t0 = time.perf_counter()
            got = est.push(b)
            if got:
                lat.append(time.perf_counter() - t0)
                t = got[-1].t
                if seconds / 3 + est.window_s < t < 2 * seconds / 3:
                    inside.append(got[-1].mass_kg)
        lat = np.array(lat) * 1e3
        out[name] = {"window_s": est.window_s, "estimates": len(lat), "latency_ms_p50": float(np.percentile(lat, 50)),
                     "latency_ms_p99": float(np.percentile(lat, 99)), "train_s": fit_s,
                     "mass_inside_median_kg": float(np.median(inside)) if inside else None}
        print(f"network {name} (default size, {epochs} epochs, trained in {fit_s:.0f} s; window {est.window_s:.2f} s, "
              f"predict hop {hop}): {len(lat)} estimates, latency p50 {out[name]['latency_ms_p50']:.1f} ms, "
              f"p99 {out[name]['latency_ms_p99']:.1f} ms; median mass while the 2 kg part is held: "
              f"{out[name]['mass_inside_median_kg'] if inside else float('nan'):.3f} kg")
    return out


def blocks(rec):
    return [Block(rec.t[i:i + 1], rec["q"][i:i + 1], rec["qd"][i:i + 1], rec["current"][i:i + 1])
            for i in range(rec.n_samples)]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--streams", type=int, default=100)
    ap.add_argument("--json", default=None)
    ap.add_argument("--network", action="store_true", help="also time the monitor with each trained network")
    a = ap.parse_args()
    spec, base, rec, (twin, traj) = replay(a.seconds)
    bl = blocks(rec)
    est = OnlineEstimator(spec, base)
    t_est, t_plain = [], []
    for b in bl:
        t0 = time.perf_counter()
        out = est.push(b)
        dt = time.perf_counter() - t0
        (t_est if out else t_plain).append(dt)
    every = np.concatenate([t_est, t_plain])
    cost_us = float(every.sum() / len(bl) * 1e6)
    lat = np.array(t_est) * 1e3
    period = 1.0 / rec.rate
    print(f"one stream, {len(bl)} samples at {rec.rate:.0f} Hz, window {est.window_s:g} s, hop {est.hop_s:g} s:")
    print(f"  cost per sample (mean over all pushes)  {cost_us:8.1f} us")
    print(f"  push without an estimate  p50 {np.percentile(t_plain, 50) * 1e6:8.1f} us   p99 "
          f"{np.percentile(t_plain, 99) * 1e6:8.1f} us")
    print(f"  per-estimate latency      p50 {np.percentile(lat, 50):8.2f} ms   p99 {np.percentile(lat, 99):8.2f} ms"
          f"   (target p99 <= 5 ms)")
    print(f"  streams one core sustains at this cost: {period / (cost_us * 1e-6):.0f} (period / cost)")

    # paced: N streams in one process, each at 125 Hz
    n = a.streams
    ests = [OnlineEstimator(spec, base) for _ in range(n)]
    n_steps = min(len(bl) // 2, int(10 * rec.rate))
    offsets = [(k * 7) % (len(bl) - n_steps) for k in range(n)]
    busy, late, max_lag, lag = 0.0, 0, 0.0, 0.0
    start = time.perf_counter()
    for i in range(n_steps):
        due = start + i * period
        wait = due - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        t0 = time.perf_counter()
        for k, e in enumerate(ests):  # streams start at different points: their hops fall on different ticks
            e.push(bl[i + offsets[k]])
        t1 = time.perf_counter()
        busy += t1 - t0
        lag = t1 - (due + period)  # > 0: this tick's samples were done after the next tick was due
        late += lag > 0
        max_lag = max(max_lag, lag)
    wall = time.perf_counter() - start
    print(f"{n} streams paced at {rec.rate:.0f} Hz for {n_steps} ticks: busy {busy / wall:.0%} of wall time; "
          f"{late / n_steps:.1%} of ticks done after the next was due, the largest lag {max_lag * 1e3:.0f} ms, "
          f"at the end {lag * 1e3:.0f} ms (the monitor's queue holds {20000 / rec.rate:.0f} s)")
    # the dashboard's side: what each sample costs its state, and one page update
    st = DashboardState({"robot": spec.name, "source": "bench", "method": "window"})
    t0 = time.perf_counter()
    for b in bl:
        st.on_block(b)
    dash_us = (time.perf_counter() - t0) / len(bl) * 1e6
    for k in range(1200):  # ten minutes of estimates
        st.on_record({"t": k * 0.5, "mass_kg": 1.0, "mass_std_kg": 0.01, "configured_kg": 1.0, "excitation": 0.2,
                      "event": None})
    t0 = time.perf_counter()
    msg, cur = st.message((0, 0))
    first_ms = (time.perf_counter() - t0) * 1e3
    t0 = time.perf_counter()
    for _ in range(50):
        st.message(cur)
    update_ms = (time.perf_counter() - t0) / 50 * 1e3
    print(f"dashboard: {dash_us:.1f} us per sample; a page's first message (10 min of estimates) {first_ms:.1f} ms, "
          f"{len(json.dumps(msg)) / 1e3:.0f} kB; each later update {update_ms:.2f} ms")
    doc = {"dashboard_us_per_sample": dash_us, "dashboard_first_message_ms": first_ms,
           "dashboard_update_ms": update_ms, "samples": len(bl), "rate_hz": rec.rate, "cost_us_per_sample": cost_us,
           "latency_ms_p50": float(np.percentile(lat, 50)), "latency_ms_p99": float(np.percentile(lat, 99)),
           "streams_at_cost": period / (cost_us * 1e-6), "paced_streams": n, "paced_busy": busy / wall,
           "paced_late_ticks": late, "paced_ticks": n_steps, "paced_max_lag_s": max_lag, "paced_final_lag_s": lag}
    if a.network:
        doc["networks"] = network_latency(spec, rec, twin, traj, a.seconds)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(doc, f, indent=1)


if __name__ == "__main__":
    main()
