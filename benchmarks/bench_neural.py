"""The networks against calibrated TS and the Cramer-Rao bound on the seed-2 protocol:
trained on `seed2-ur5` (9 loads 0-4 kg), tested on `seed2-ur5-unseen` (81 loads at 0.05 kg),
both from the default twin; then the same trained models on the unseen loads from another
twin (`--mismatch`: TwinConfig fields as JSON, e.g. a suite member's), and (`--own`) each
model trained on that twin's own `seed2-ur5` runs and tested on its unseen loads; and physics_fno,
trained on the UR5, on other robots without retraining (`--transfer`: their own
excitation, loads 0.25-4 kg, their own unloaded run given). The mismatched twin is read as
recorded, through TS's calibration on its 2 kg run ("cal."), and through that calibration
with the network calibrated on the same run too ("+known", read_known).

    .venv/bin/python benchmarks/bench_neural.py [--models physics_fno,fno,fno_ffnn,ffnn,fcn] [--epochs 150]
        [--seeds 0,1,2] [--reps 2] [--mismatch '{"noise_ar1": 0.9, "gain_error": 0.1}'] [--own] [--validation loads]
        [--cache DIR] [--json rows.json] [--size 16x8x3] [--references 1,1.5,2,2.5,3]

Prints per method: RMSE, MAE, largest relative error (loads >= 0.5 kg), error-load
correlation r (seed 1 Table 3), coverage of the stated 2 std, training time, and latency of
one identification (batch 1, one thread; PyTorch and ONNX Runtime) with its ratio to TS.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from payloadid.errors import PayloadIDError
from payloadid.evaluation.metrics import load_metrics
from payloadid.identification import TorqueSolution, calibrate
from payloadid.identification.crlb import crlb_difference, twin_noise
from payloadid.neural import ESTIMATORS
from payloadid.recording.dataset import Dataset
from payloadid.robots import get_robot
from payloadid.sim import PROTOCOLS, TwinConfig, simulate


def dataset(name, folder, cfg=None, seed=0, reps=None):
    proto = PROTOCOLS[name]
    if reps is not None:
        from dataclasses import replace

        proto = replace(proto, repetitions=reps)
    if not (Path(folder) / "index.parquet").is_file():  # a --cache folder may hold it from an earlier run
        simulate(proto, folder, seed=seed, cfg=cfg, workers=2)
    ds = Dataset(folder)
    recs = [ds.load(f) for f in ds.index["file"]]
    return recs, np.nan_to_num(ds.index["mass"].to_numpy(float))


def latency(est, rec, reps=50):
    torch.set_num_threads(1)
    full = per_call(lambda: est.predict([rec]), reps)
    w = est._run_windows(rec)[:1]  # one window, as the deployed model sees it
    if not est.exports_onnx:  # variable K routes each run to one of its networks: no single graph
        return {"predict_run_s": full, "torch_window_s": float("nan"), "onnx_window_s": float("nan"),
                "onnx_windows_per_s_2cores": float("nan"), "windows_per_run": int(est.last_[0]["windows"])}
    with tempfile.TemporaryDirectory() as d:
        import onnxruntime as ort

        p = Path(d) / "m.onnx"
        est.export_onnx(p)

        def session(threads):
            so = ort.SessionOptions()
            so.intra_op_num_threads = threads
            return ort.InferenceSession(str(p), so, providers=["CPUExecutionProvider"])

        one, two = session(1), session(2)
        big = np.repeat(w, 256, axis=0)
        onnx_one = per_call(lambda: one.run(None, {"x": w}), 200)
        throughput = big.shape[0] / per_call(lambda: two.run(None, {"x": big}), 5)
    net = _one_window(est)
    with torch.no_grad():
        xt = torch.from_numpy(w)
        torch_one = per_call(lambda: net(xt), 200)
    return {"predict_run_s": full, "torch_window_s": torch_one, "onnx_window_s": onnx_one,
            "onnx_windows_per_s_2cores": throughput, "windows_per_run": int(est.last_[0]["windows"])}


def per_call(fn, reps: int) -> float:
    """Seconds a call, after one call to warm up."""
    fn()
    t0 = time.perf_counter()
    for _ in range(reps):
        fn()
    return (time.perf_counter() - t0) / reps


def _one_window(est):
    from payloadid.neural.estimator import _Deployed

    return _Deployed(est).eval()


def reference_ensemble(spec, net, runs, truth, masses, unloaded_runs) -> list[dict]:
    """One calibration of the mismatched twin a reference run (the run nearest each mass) and
    unloaded run (each of unloaded_runs, runs of the same trajectory at 0 kg), then the
    network and TS read every other loaded run through it, against that unloaded run. Runs of
    one calibration share its error, so their coverage is one draw of it; over references
    and unloaded runs the calibration's own error is drawn again (its noise; the twin's
    form stays). The network also as read_known calibrates it on that reference run."""
    out = []
    for u, unl in enumerate(unloaded_runs):
        for m in masses:
            k = int(np.argmin(np.abs(truth - m)))
            cal = calibrate(spec, unl, runs[k], float(truth[k]))
            keep = [i for i in range(len(runs)) if i != k and truth[i] > 0]
            net.use_calibration(cal)
            res = net.predict([runs[i] for i in keep], unloaded=unl)
            est, std = np.array([r["mass_kg"] for r in res]), np.array([r["mass_std_kg"] for r in res])
            # and the network calibrated itself on the same reference run (read_known)
            res = net.read_known(runs[k], float(truth[k]), unloaded=unl).predict([runs[i] for i in keep], unloaded=unl)
            kn_est, kn_std = np.array([r["mass_kg"] for r in res]), np.array([r["mass_std_kg"] for r in res])
            ts = [TorqueSolution(spec, calibration=cal).fit(runs[i], unl) for i in keep]
            ts_est, ts_std = np.array([e.mass_ for e in ts]), np.array([e.mass_std_ for e in ts])
            t = truth[keep]
            out.append({"unloaded": u, "reference_kg": float(truth[k]), "net": load_metrics(est, std, t),
                        "ts": load_metrics(ts_est, ts_std, t), "known": load_metrics(kn_est, kn_std, t),
                        "known_mean_err_g": float(np.mean(kn_est - t)) * 1e3, "known_z": (kn_est - t) / kn_std,
                        "net_mean_err_g": float(np.mean(est - t)) * 1e3,
                        "ts_mean_err_g": float(np.mean(ts_est - t)) * 1e3,
                        "net_z": (est - t) / std, "ts_z": (ts_est - t) / ts_std})
    net.use_calibration(None)
    return out


def distinct_runs(runs) -> list:
    """The runs with different currents (two datasets of one twin and seed share their first runs)."""
    out = []
    for r in runs:
        if not any(np.array_equal(r.signals["current"], o.signals["current"]) for o in out):
            out.append(r)
    return out


def transfer_rows(net, robots) -> dict:
    """physics_fno on other robots: each with its own designed excitation and loads."""
    from dataclasses import replace

    out = {}
    for robot in robots:
        with tempfile.TemporaryDirectory() as d:
            proto = replace(PROTOCOLS["seed2-ur5-unseen"], robots=(robot,),
                            loads=tuple(np.round(np.arange(0.0, 4.001, 0.25), 3)))
            simulate(proto, Path(d), workers=2)
            ds = Dataset(d)
            runs = [ds.load(f) for f in ds.index["file"]]
        truth = np.nan_to_num(ds.index["mass"].to_numpy(float))
        u = runs[int(np.argmin(truth))]
        keep = truth > 0
        net.use_robot(robot)
        loaded = [r for r, k in zip(runs, keep) if k]
        res = net.predict(loaded, unloaded=u)
        est = np.array([r["mass_kg"] for r in res])
        std = np.array([r["mass_std_kg"] for r in res])
        spec = get_robot(robot)
        ts = np.array([TorqueSolution(spec).fit(r, u).mass_ for r in loaded])
        m = load_metrics(est, std, truth[keep])
        m["ts_rmse_g"] = float(np.sqrt(np.mean((ts - truth[keep]) ** 2)) * 1e3)
        # with one known mass on that robot (its 2 kg run): TS calibrated on it, the network through
        # that calibration and calibrated on the same run (read_known)
        ref = int(np.argmin(np.abs(truth - 2.0)))
        cal = calibrate(spec, u, runs[ref], float(truth[ref]))
        ts = np.array([TorqueSolution(spec, calibration=cal).fit(r, u).mass_ for r in loaded])
        m["ts_known_rmse_g"] = float(np.sqrt(np.mean((ts - truth[keep]) ** 2)) * 1e3)
        try:
            res = net.use_calibration(cal).read_known(runs[ref], float(truth[ref]), unloaded=u).predict(loaded, unloaded=u)
            m["known"] = load_metrics(np.array([r["mass_kg"] for r in res]), np.array([r["mass_std_kg"] for r in res]),
                                      truth[keep])
        except PayloadIDError as e:  # it reads that run too far off to take a gain from
            m["known"] = str(e)
        net.use_calibration(None)
        out[robot] = m
    net.use_robot("ur5")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default="physics_fno,fno,fno_ffnn,ffnn,fcn")
    ap.add_argument("--transfer", default="ur10e,kuka_kr20", help="robots physics_fno is tested on without retraining")
    ap.add_argument("--epochs", type=int, default=150)
    ap.add_argument("--seeds", default="0", help="the networks' training seeds, each trained and tested (the data "
                                                "stay); with more than one, each row names its seed and a summary "
                                                "gives the spread")
    ap.add_argument("--reps", type=int, default=None, help="repetitions of each training load (default: the protocol's)")
    ap.add_argument("--mismatch", default='{"noise_ar1": 0.9, "gain_error": 0.1, "gain_distribution": "uniform"}')
    ap.add_argument("--own", action="store_true", help="also train on the mismatched twin and test on it")
    ap.add_argument("--validation", default="loads", help="what training holds out: loads | recordings")
    ap.add_argument("--cache", default=None, help="folder that keeps the simulated datasets between runs")
    ap.add_argument("--json", default=None)
    ap.add_argument("--size", default=None, help="the networks' width x modes x layers (default: train's)")
    ap.add_argument("--references", default="", help="masses (kg) of the mismatched twin's runs to calibrate on, "
                                                     "one calibration each (and each unloaded run: the twin's, with "
                                                     "--own its training set's too): the first seed's networks and "
                                                     "TS read the other runs through each")
    a = ap.parse_args(argv)
    size = dict(zip(("width", "modes", "layers"), map(int, a.size.split("x")))) if a.size else {}
    spec = get_robot("ur5")
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        d = a.cache or tmp
        cache_key = f"{a.reps}-{json.dumps(json.loads(a.mismatch), sort_keys=True)}"
        if a.cache:  # the mismatched twin's folders are named by its settings
            d = str(Path(a.cache) / hashlib.sha1(cache_key.encode()).hexdigest()[:10])
        train, m_train = dataset("seed2-ur5", Path(d) / "train", reps=a.reps)
        test, m_test = dataset("seed2-ur5-unseen", Path(d) / "test")
        mis_cfg = TwinConfig(**json.loads(a.mismatch))
        mis, m_mis = dataset("seed2-ur5-unseen", Path(d) / "mis", cfg=mis_cfg, seed=0)
        own_train, m_own = dataset("seed2-ur5", Path(d) / "own", cfg=mis_cfg, reps=a.reps) if a.own else (None, None)
    print(f"validation: {a.validation}; data: {len(train)} training runs, {len(test)} unseen-load runs, {len(mis)} unseen-load runs of the "
          f"mismatched twin {a.mismatch} ({time.perf_counter() - t0:.0f} s)")
    rows = []
    # TS, calibrated on the training set's unloaded run and its 2 kg run (what a user has)
    u = train[int(np.argmin(m_train))]
    ref_k = int(np.argmin(np.abs(m_train - 2.0)))
    cals = {}
    for label, runs, truth in (("default twin", test, m_test), ("mismatched twin", mis, m_mis)):
        cal = cals[label] = calibrate(spec, u if label == "default twin" else runs[int(np.argmin(truth))],
                        train[ref_k] if label == "default twin" else runs[int(np.argmin(np.abs(truth - 2.0)))],
                        2.0)
        unl = u if label == "default twin" else runs[int(np.argmin(truth))]
        est, std, times = [], [], []
        for r in runs:
            t1 = time.perf_counter()
            try:
                e = TorqueSolution(spec, calibration=cal).fit(r, unl)
            except PayloadIDError:  # TS refuses a run no heavier than the unloaded one: it reports nothing carried
                est.append(0.0)
                std.append(0.0)
                continue
            times.append(time.perf_counter() - t1)
            est.append(e.mass_)
            std.append(e.mass_std_)
        rows.append({"method": "TS (calibrated)", "test": label, **load_metrics(np.array(est), np.array(std), truth),
                     "fit_s": float(np.median(times))})
    ts_time = rows[0]["fit_s"]
    noise, rho = twin_noise(TwinConfig().to_dict(), spec.dof)
    cr = [np.sqrt(crlb_difference(spec, r, noise, spec.torque_per_amp(), cols=[0, 1, 2, 3], unloaded=u,
                                  ar1=rho)[0, 0]) for r in test[::10]]
    print(f"Cramer-Rao bound on the mass (TS's protocol, mass and COM): median {np.median(cr) * 1e3:.2f} g")
    transfer, lines, references = {}, {}, {}
    seeds = [int(x) for x in str(a.seeds).split(",")]
    for name, seed in ((n, sd) for n in a.models.split(",") for sd in seeds):
        t1 = time.perf_counter()
        net = ESTIMATORS[name](epochs=a.epochs, seed=seed, validation=a.validation, **size).fit(train, m_train)
        lines[(name, seed)] = net.output_fit_  # the output's line training ended with
        if name == "physics_fno" and seed == seeds[0]:  # on the first seed only
            transfer = transfer_rows(net, a.transfer.split(",") if a.transfer else [])
        train_s = time.perf_counter() - t1
        lat = latency(net, test[0])
        # the mismatched twin once as recorded and once read through the calibration TS has
        # there (predict --calibration: its currents on the training runs' drive scale)
        tests = [("default twin", test, m_test), ("mismatched twin", mis, m_mis), ("mismatched, cal.", mis, m_mis),
                 ("mismatched, +known", mis, m_mis)]
        zeros = np.flatnonzero(np.asarray(m_train) == 0)
        if net.needs_unloaded and len(zeros) > 1:  # the training drive, another of its unloaded runs than the model's
            tests.insert(1, ("default, other 0 kg", test, m_test))
        for label, runs, truth in tests:
            # physics_fno takes the torque difference: against that twin's own unloaded run
            own = {"default twin": None, "default, other 0 kg": train[zeros[-1]] if len(zeros) > 1 else None}.get(
                label, runs[int(np.argmin(truth))])
            net.use_calibration(cals["mismatched twin"] if label in ("mismatched, cal.", "mismatched, +known")
                                else None)
            if label == "mismatched, +known":  # and the network calibrated itself on the calibration's 2 kg run
                ref = int(np.argmin(np.abs(truth - 2.0)))
                try:
                    net.read_known(runs[ref], float(truth[ref]), unloaded=own)
                except PayloadIDError as e:  # it reads that run too far off to take a gain from
                    print(f"{name}: no {label} row: {e}")
                    continue
            out = net.predict(runs, unloaded=own)
            est = np.array([o["mass_kg"] for o in out])
            std = np.array([o["mass_std_kg"] for o in out])
            rows.append({"method": name, "seed": seed, "test": label, **load_metrics(est, std, truth),
                         "train_s": train_s, "epochs": len(net.history_), **lat,
                         "ratio_to_ts_onnx": ts_time / lat["onnx_window_s"],
                         "ratio_to_ts_run": ts_time / lat["predict_run_s"]})
        net.use_calibration(None)
        if a.references and seed == seeds[0]:  # the twin's unloaded run, and with --own its training set's others
            unloaded = distinct_runs([mis[int(np.argmin(m_mis))]] + (
                [own_train[i] for i in np.flatnonzero(np.asarray(m_own) == 0)] if a.own else []))
            references[name] = reference_ensemble(spec, net, mis, m_mis, [float(x) for x in a.references.split(",")],
                                                  unloaded)
        if a.own:  # trained and tested on the same member: what the model can do on that twin
            t1 = time.perf_counter()
            own = ESTIMATORS[name](epochs=a.epochs, seed=seed, validation=a.validation, **size).fit(own_train, m_own)
            own_s = time.perf_counter() - t1
            out = own.predict(mis, unloaded=mis[int(np.argmin(m_mis))])
            est = np.array([o["mass_kg"] for o in out])
            std = np.array([o["mass_std_kg"] for o in out])
            rows.append({"method": name, "seed": seed, "test": "mismatched, own", **load_metrics(est, std, m_mis),
                         "train_s": own_s, "epochs": len(own.history_), **lat,
                         "ratio_to_ts_onnx": ts_time / lat["onnx_window_s"],
                         "ratio_to_ts_run": ts_time / lat["predict_run_s"]})
    print(f"{'method':16s} {'test':16s} {'RMSE g':>7s} {'MAE g':>7s} {'max rel %':>9s} {'r':>6s} {'cover':>6s} "
          f"{'std g':>6s} {'train s':>7s} {'run ms':>7s} {'onnx ms':>8s} {'TS/onnx':>8s} {'onnx/s':>8s}")
    for r in rows:
        extra = (f"{r['train_s']:7.0f} {r['predict_run_s'] * 1e3:7.2f} {r['onnx_window_s'] * 1e3:8.3f} "
                 f"{r['ratio_to_ts_onnx']:8.0f} {r['onnx_windows_per_s_2cores']:8.0f}" if "train_s" in r
                 else f"{'':7s} {r['fit_s'] * 1e3:7.1f}")
        method = r["method"] + (f" s{r['seed']}" if len(seeds) > 1 and "seed" in r else "")
        print(f"{method:16s} {r['test']:16s} {r['rmse_g']:7.1f} {r['mae_g']:7.1f} {r['max_rel_pct']:9.2f} "
              f"{r['r_error_load']:6.2f} {r['coverage_2std']:6.0%} {r['median_std_g']:6.1f} {extra}")
    if len(seeds) > 1:  # the spread over the training seeds, per network and test
        for name in a.models.split(","):
            for label in dict.fromkeys(r["test"] for r in rows if r["method"] == name):
                mine = [r for r in rows if r["method"] == name and r["test"] == label]
                rmse = ", ".join(f"{r['rmse_g']:.1f}" for r in mine)
                cover = ", ".join(f"{r['coverage_2std']:.0%}" for r in mine)
                mean = np.mean([r["rmse_g"] for r in mine])
                print(f"{name} {label}, seeds {a.seeds}: RMSE {rmse} g (mean {mean:.1f}); coverage {cover}")
    for (name, seed), line in lines.items():
        print(f"{name} seed {seed}: mass read as {line[0] * 1e3:+.1f} g + {line[1]:.4f} x the network's output "
              "(its line on its training runs)")
    for name, rows_r in references.items():
        print(f"{name} (seed {seeds[0]}) and TS on the mismatched twin, one calibration a reference run and unloaded "
              "run (unloaded 0: the unseen-load set's, 1 on: the --own training set's; the reference left out):")
        for r in rows_r:
            print(f"  unloaded {r['unloaded']}, reference {r['reference_kg']:.2f} kg: {name} RMSE "
                  f"{r['net']['rmse_g']:.1f} g, cover {r['net']['coverage_2std']:.0%}, median std {r['net']['median_std_g']:.1f} g, mean error "
                  f"{r['net_mean_err_g']:+.1f} g; TS RMSE {r['ts']['rmse_g']:.1f} g, cover {r['ts']['coverage_2std']:.0%}, "
                  f"median std {r['ts']['median_std_g']:.1f} g, mean error {r['ts_mean_err_g']:+.1f} g")
        for r in rows_r:
            print(f"  unloaded {r['unloaded']}, reference {r['reference_kg']:.2f} kg, {name} calibrated on the reference "
                  f"run too (read_known): RMSE {r['known']['rmse_g']:.1f} g, cover {r['known']['coverage_2std']:.0%}, "
                  f"median std {r['known']['median_std_g']:.1f} g, mean error {r['known_mean_err_g']:+.1f} g")
        for who in ("net", "known", "ts"):
            z = np.concatenate([r[f"{who}_z"] for r in rows_r])
            rmse = np.sqrt(np.mean([r[who]["rmse_g"] ** 2 for r in rows_r]))
            print(f"  {dict(net=name, known=name + ' + known run', ts='TS')[who]} over the {len(rows_r)} calibrations: "
                  f"RMSE {rmse:.1f} g, coverage "
                  f"{np.mean(np.abs(z) <= 2):.0%} of {z.size}; the references' mean error in std units "
                  + ", ".join(f"{np.mean(r[f'{who}_z']):+.2f}" for r in rows_r))
    for robot, r in transfer.items():
        print(f"physics_fno trained on ur5, tested on {robot} (no retraining): RMSE {r['rmse_g']:.1f} g, MAE "
              f"{r['mae_g']:.1f} g, max rel {r['max_rel_pct']:.2f} %, cover {r['coverage_2std']:.0%}; TS with nominal "
              f"gains on the same runs: RMSE {r['ts_rmse_g']:.1f} g")
        k = r.pop("known")
        said = k if isinstance(k, str) else (f"RMSE {k['rmse_g']:.1f} g, MAE {k['mae_g']:.1f} g, max rel "
                                            f"{k['max_rel_pct']:.2f} %, cover {k['coverage_2std']:.0%}")
        print(f"  with one known mass on {robot} (its 2 kg run; TS calibrated on it, the network through that "
              f"calibration and read_known): physics_fno {said}; TS RMSE {r['ts_known_rmse_g']:.1f} g")
        rows.append({"method": "physics_fno", "test": f"transfer to {robot}", **r})
        if not isinstance(k, str):
            rows.append({"method": "physics_fno", "test": f"transfer to {robot}, +known", **k})
    print(f"total {time.perf_counter() - t0:.0f} s")
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
