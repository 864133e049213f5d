"""Figures of merit of a set of payload estimates against the true masses (one place, so every
table of the benchmark and the benchmarks/ scripts compute them the same way)."""

from __future__ import annotations

import numpy as np

SMALL_LOAD = 0.5  # kg: relative errors are reported from here up (seed 2 quotes them above 0.5 kg)


def load_metrics(estimate, std, truth) -> dict:
    """RMSE, MAE (g), largest and mean relative error (loads >= 0.5 kg, %), the error-load
    correlation r (seed 1 Table 3), the coverage of the stated 2 std and the median stated std
    (a coverage is only worth the width that buys it)."""
    est, std, truth = (np.asarray(x, float) for x in (estimate, std, truth))
    ok = np.isfinite(est)
    err = est[ok] - truth[ok]
    big = truth[ok] >= SMALL_LOAD
    rel = np.abs(err[big]) / truth[ok][big] if big.any() else np.array([np.nan])
    return {"n": int(ok.sum()), "failed": int((~ok).sum()),
            "rmse_g": float(np.sqrt(np.mean(err**2)) * 1e3) if err.size else float("nan"),
            "mae_g": float(np.mean(np.abs(err)) * 1e3) if err.size else float("nan"),
            "max_rel_pct": float(np.max(rel) * 100), "mean_rel_pct": float(np.mean(rel) * 100),
            "r_error_load": float(np.corrcoef(err, truth[ok])[0, 1]) if err.size > 2 and np.std(err) > 0 else 0.0,
            "coverage_2std": float(np.mean(np.abs(err) <= 2 * std[ok])) if err.size else float("nan"),
            "median_std_g": float(np.median(std[ok]) * 1e3) if err.size else float("nan")}
