"""Uniform clocks, trimming, and time alignment of two runs of the same trajectory."""

from __future__ import annotations

import numpy as np

from payloadid.errors import PayloadIDError
from payloadid.recording.record import Recording


def too_few(rec: Recording, least: int) -> None:
    if rec.n_samples < least:
        raise PayloadIDError(f"{rec.meta.get('source', 'recording')} holds {rec.n_samples} sample(s): too few for "
                             "a run.")


def resample(rec: Recording, rate: float | None = None, t0: float | None = None, n: int | None = None,
             signals=None) -> Recording:
    """Linear interpolation onto t0 + k / rate (drops and jitter go away). Default: the
    recording's median rate from its first sample to its last."""
    too_few(rec, 2)  # also where a rate is given: interpolation needs two samples
    rate = rate or rec.rate
    if not np.isfinite(rate) or rate <= 0:
        raise PayloadIDError(f"{rec.meta.get('source', 'recording')}: cannot resample with too few samples.")
    t0 = rec.t[0] if t0 is None else t0
    if n is None:
        n = int(np.floor((rec.t[-1] - t0) * rate + 1e-9)) + 1
    t = t0 + np.arange(n) / rate
    idx = np.clip(np.searchsorted(rec.t, t, side="right") - 1, 0, rec.n_samples - 2)
    w = np.clip((t - rec.t[idx]) / (rec.t[idx + 1] - rec.t[idx]), 0.0, 1.0)[:, None]
    names = rec.signals if signals is None else signals
    # take, not fancy indexing: several times faster on (N, nv) arrays
    sig = {k: (x := rec.signals[k]).take(idx, 0) * (1 - w) + x.take(idx + 1, 0) * w for k in names}
    meta = dict(rec.meta, sample_rate=rate)
    return Recording(t, sig, meta, list(rec.problems))


def trim(rec: Recording, start: float, end: float | None = None) -> Recording:
    """Drop `start` seconds at the beginning and `end` (default: start) at the end."""
    end = start if end is None else end
    keep = (rec.t >= rec.t[0] + start) & (rec.t <= rec.t[-1] - end)
    if keep.sum() < 10:
        raise PayloadIDError(f"{rec.meta.get('source', 'recording')}: trimming {start:g} s and {end:g} s leaves "
                             f"{int(keep.sum())} samples.")
    return Recording(rec.t[keep], {k: v[keep] for k, v in rec.signals.items()}, dict(rec.meta), list(rec.problems))


def cut(rec: Recording, start: float | None = None, stop: float | None = None) -> Recording:
    """Keep the samples from `start` to `stop` seconds (the recording's own clock)."""
    lo = rec.t[0] if start is None else start
    hi = rec.t[-1] if stop is None else stop
    keep = (rec.t >= lo) & (rec.t <= hi)
    if keep.sum() < 10:
        raise PayloadIDError(f"{rec.meta.get('source', 'recording')}: from {lo:g} s to {hi:g} s there are only "
                             f"{int(keep.sum())} samples (the run spans {rec.t[0]:g} to {rec.t[-1]:g} s).")
    return Recording(rec.t[keep], {k: v[keep] for k, v in rec.signals.items()}, dict(rec.meta), list(rec.problems))


def _xcorr(a: np.ndarray, b: np.ndarray):
    """Cross-correlation xc[L] = sum_k a[k] b[k + L] over all lags, summed over columns,
    with the overlap (number of terms) of each lag."""
    n = a.shape[0] + b.shape[0] - 1
    nfft = 1 << (n - 1).bit_length()
    fa, fb = np.fft.rfft(a, nfft, axis=0), np.fft.rfft(b, nfft, axis=0)
    xc = np.fft.irfft((np.conj(fa) * fb).sum(axis=1), nfft)  # summed over columns before the inverse: one transform
    lags = np.arange(nfft)
    lags[lags >= nfft // 2] -= nfft
    overlap = np.minimum(a.shape[0], b.shape[0] - lags) - np.maximum(0, -lags)
    return xc, lags, overlap


def _mismatch(a, b, lag: int) -> float:
    """Mean squared difference of a[k] and b[k + lag] over their overlap."""
    lo, hi = max(0, -lag), min(a.shape[0], b.shape[0] - lag)
    return float(np.mean((a[lo:hi] - b[lo + lag:hi + lag]) ** 2)) if hi > lo else np.inf


def find_lag(a: np.ndarray, b: np.ndarray, coarse: int = 4) -> float:
    """Lag L (samples, fractional) such that b[k + L] matches a[k], by cross-correlation of
    the mean-removed signals (N, nv) summed over joints: found on every `coarse`-th sample
    (positions are smooth), refined at full rate by the smallest mean squared difference,
    then below one sample by a parabola through it (smooth signals make it quadratic)."""
    ac, bc = a[::coarse], b[::coarse]
    xc, lags, overlap = _xcorr(ac - a.mean(0), bc - b.mean(0))
    # unnormalised: a periodic excitation also matches one period off, with half the overlap
    ok = overlap > 0.5 * min(a.shape[0], b.shape[0]) / coarse
    starts = [int(lags[int(np.argmax(np.where(ok, xc, -np.inf)))])]
    # and the smallest mean squared difference over the overlap (a part of a run, --start /
    # --stop, inside a whole one: there the correlation favours where the other run is large)
    raw, _, _ = _xcorr(ac, bc)
    ca = np.concatenate([[0.0], np.cumsum((ac**2).sum(1))])
    cb = np.concatenate([[0.0], np.cumsum((bc**2).sum(1))])
    lo = np.clip(np.maximum(0, -lags), 0, ac.shape[0])
    hi = np.clip(np.minimum(ac.shape[0], bc.shape[0] - lags), 0, ac.shape[0])
    hi = np.maximum(hi, lo)
    sq = ca[hi] - ca[lo] + cb[np.clip(hi + lags, 0, bc.shape[0])] - cb[np.clip(lo + lags, 0, bc.shape[0])] - 2 * raw
    starts.append(int(lags[int(np.argmin(np.where(ok, sq / np.maximum(overlap, 1), np.inf)))]))
    vals, picks = {}, []
    for k0 in (s0 * coarse for s0 in starts):
        vals.update({j: _mismatch(a, b, j) for j in range(k0 - coarse - 1, k0 + coarse + 2) if j not in vals})
        picks.append(min(range(k0 - coarse, k0 + coarse + 1), key=vals.get))
    # the correlation's lag unless the other fits far better (a periodic run one period off
    # fits as well over half the overlap: the larger overlap wins then)
    k = picks[1] if vals[picks[1]] < 0.25 * vals[picks[0]] else picks[0]
    y0, y1, y2 = vals[k - 1], vals[k], vals[k + 1]
    frac = 0.0
    if np.isfinite(y0 + y2) and (y0 - 2 * y1 + y2) > 0:
        frac = float(np.clip(0.5 * (y0 - y2) / (y0 - 2 * y1 + y2), -0.5, 0.5))
    return float(k + frac)


def align_pair(unloaded: Recording, loaded: Recording, rate: float | None = None,
               max_rms: float = 0.05, signals=None) -> tuple[Recording, Recording, dict]:
    """Both runs on one uniform clock over their common part, the loaded run shifted onto
    the unloaded one. Raises when the positions still differ by more than max_rms (rad RMS)."""
    src_u, src_l = unloaded.meta.get("source", "unloaded run"), loaded.meta.get("source", "loaded run")
    if unloaded.dof != loaded.dof:
        raise PayloadIDError(f"{src_u} has {unloaded.dof} joints and {src_l} has {loaded.dof}.")
    for r in (unloaded, loaded):
        too_few(r, 10)  # as trim and cut ask
    rate = rate or unloaded.rate
    u = resample(unloaded, rate, signals=["q"])
    lo = resample(loaded, rate, signals=["q"])
    lag = find_lag(u["q"], lo["q"])  # loaded sample k + lag matches unloaded sample k
    shift = lag / rate + lo.t[0] - u.t[0]
    # common part on the unloaded clock
    t_lo, t_hi = max(u.t[0], loaded.t[0] - shift), min(u.t[-1], loaded.t[-1] - shift)
    if t_hi - t_lo < 0.5 * (u.t[-1] - u.t[0]):
        raise PayloadIDError(f"{src_u} and {src_l} overlap for only {max(t_hi - t_lo, 0):.2f} s after alignment "
                             f"(they last {u.t[-1] - u.t[0]:.2f} s and {loaded.t[-1] - loaded.t[0]:.2f} s); are they "
                             "runs of the same trajectory?")
    n = int(np.floor((t_hi - t_lo) * rate + 1e-9)) + 1
    u2 = resample(unloaded, rate, t0=t_lo, n=n, signals=signals)
    l2 = resample(loaded, rate, t0=t_lo + shift, n=n, signals=signals)
    l2 = Recording(u2.t.copy(), l2.signals, l2.meta, l2.problems)
    rms = float(np.sqrt(np.mean((u2["q"] - l2["q"]) ** 2)))
    if rms > max_rms:
        raise PayloadIDError(f"{src_u} and {src_l} are not runs of the same trajectory: after the best time "
                             f"alignment their joint positions still differ by {rms:.3g} rad RMS (limit {max_rms:g}).")
    return u2, l2, {"lag_s": float(shift), "position_rms_rad": rms, "rate": rate, "samples": n}
