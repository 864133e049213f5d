"""Smoothing and differentiation of sampled signals; arrays are (N, ...) with time first.

Seed 1 smooths with a moving average, seed 2 with a zero-phase Butterworth low-pass
(10 Hz) and robust local regression (RLOESS). Accelerations are central differences of
the velocity, then filtered like everything else.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import scipy.signal

from payloadid.errors import PayloadIDError


def moving_average(x, window: int) -> np.ndarray:
    """Centred moving average over an odd window (edges use the samples that exist)."""
    x = np.asarray(x, float)
    if window < 1 or window % 2 == 0:
        raise PayloadIDError(f"moving-average window must be a positive odd number of samples, got {window}.")
    if window == 1:
        return x.copy()
    h = window // 2
    pad = np.concatenate([np.repeat(x[:1], h, 0), x, np.repeat(x[-1:], h, 0)])  # edge values repeated
    c = np.cumsum(np.concatenate([np.zeros((1,) + x.shape[1:]), pad]), axis=0)
    return (c[window:] - c[:-window]) / window


def butter_lowpass(x, rate: float, cutoff: float = 10.0, order: int = 4) -> np.ndarray:
    """Zero-phase (forward-backward) Butterworth low-pass along time."""
    x = np.asarray(x, float)
    if not 0 < cutoff < rate / 2:
        raise PayloadIDError(f"low-pass cut-off {cutoff:g} Hz must lie between 0 and half the sample rate "
                             f"({rate / 2:g} Hz).")
    coef, zi = _butter(order, float(cutoff), float(rate))
    sections = (order + 1) // 2  # second-order sections, whichever form the coefficients take
    padlen = min(3 * (2 * sections + 1) * 3, x.shape[0] - 1)
    # scipy's sosfiltfilt (filtfilt in transfer-function form) with its initial conditions computed once per filter
    ext = np.concatenate([2 * x[:1] - x[padlen:0:-1], x, 2 * x[-1:] - x[-2:-padlen - 2:-1]]) if padlen else x
    state = zi.reshape(zi.shape + (1,) * (x.ndim - 1))
    run = (lambda z, y0: scipy.signal.sosfilt(coef, z, axis=0, zi=state * y0)) if isinstance(coef, np.ndarray) \
        else (lambda z, y0: scipy.signal.lfilter(*coef, z, axis=0, zi=state * y0))
    y, _ = run(ext, ext[:1])
    y, _ = run(y[::-1], y[-1:])
    y = y[::-1]
    return y[padlen:len(y) - padlen]


# Below this cut-off / rate the transfer-function form loses digits (5e-12 relative at 0.02,
# 5e-8 at 0.002); above it, it is the same filter and a third faster than second-order sections.
BA_MIN_RATIO = 0.02


@lru_cache(maxsize=32)
def _butter(order: int, cutoff: float, rate: float):
    """(sos, zi) or ((b, a), zi): the filter's coefficients and its steady-state initial state."""
    if order <= 4 and cutoff / rate >= BA_MIN_RATIO:
        b, a = scipy.signal.butter(order, cutoff, fs=rate)
        return (b, a), scipy.signal.lfilter_zi(b, a)
    sos = scipy.signal.butter(order, cutoff, fs=rate, output="sos")
    return sos, scipy.signal.sosfilt_zi(sos)


def rloess(x, span: int = 25, iterations: int = 2) -> np.ndarray:
    """Robust local quadratic regression (MATLAB's 'rloess'): tricube weights over `span`
    samples, then `iterations` bisquare reweightings that discount outliers (6 MAD).

    The first robust weights come from residuals about a 7-sample running median rather
    than about the plain local fit, which a spike drags along with all its neighbours."""
    x = np.asarray(x, float)
    n = x.shape[0]
    if span < 5 or span > n:
        raise PayloadIDError(f"RLOESS span must be between 5 samples and the signal length ({n}), got {span}.")
    flat = x.reshape(n, -1)
    h = span // 2
    # For each output sample, the window of `span` neighbours (clamped at the edges).
    start = np.clip(np.arange(n) - h, 0, n - span)
    idx = start[:, None] + np.arange(span)[None, :]  # (n, span)
    u = idx - np.arange(n)[:, None]  # offsets from the centre sample
    dmax = np.abs(u).max(axis=1, keepdims=True) + 1.0
    w0 = (1 - (np.abs(u) / dmax) ** 3) ** 3  # tricube, (n, span)
    v = np.stack([np.ones_like(u, float), u, u**2.0], axis=-1)  # (n, span, 3)
    out = np.empty_like(flat)
    for c in range(flat.shape[1]):
        y = flat[idx, c]  # (n, span)
        med = np.median(np.lib.stride_tricks.sliding_window_view(
            np.pad(flat[:, c], 3, mode="edge"), 7), axis=1)
        robust = _bisquare(flat[:, c] - med)[idx] if iterations > 0 else np.ones_like(y)
        for it in range(iterations + 1):
            w = w0 * (robust + 1e-9)  # the floor keeps a window of outliers solvable
            a = np.einsum("ns,nsi,nsj->nij", w, v, v) + 1e-12 * np.eye(3)
            b = np.einsum("ns,nsi,ns->ni", w, v, y)
            beta = np.linalg.solve(a, b[..., None])[..., 0]  # (n, 3)
            if it == iterations:
                break
            robust = _bisquare(flat[:, c] - beta[:, 0])[idx]  # residual of each sample from its own fit
        out[:, c] = beta[:, 0]  # offsets are from the output sample, so its value is beta0
    return out.reshape(x.shape)


def _bisquare(r: np.ndarray) -> np.ndarray:
    scale = 6 * np.median(np.abs(r))
    if not scale > 0:  # at least half the residuals exactly zero (a quantised, resting signal): only those count
        return (r == 0).astype(float)
    rr = np.clip(r / scale, -1.0, 1.0)
    return (1 - rr**2) ** 2


def central_difference(x, dt: float) -> np.ndarray:
    """Derivative by central differences (second order inside, one-sided at the ends)."""
    x = np.asarray(x, float)
    if x.shape[0] < 3:
        raise PayloadIDError(f"need at least 3 samples to differentiate, got {x.shape[0]}.")
    return np.gradient(x, dt, axis=0, edge_order=2)


FILTERS = ("butterworth", "moving_average", "rloess", "none")


def smooth(x, rate: float, method: str = "butterworth", cutoff: float = 10.0, window: int = 5,
           span: int = 25) -> np.ndarray:
    if method == "butterworth":
        return butter_lowpass(x, rate, cutoff)
    if method == "moving_average":
        return moving_average(x, window)
    if method == "rloess":
        return rloess(x, span)
    if method == "none":
        return np.asarray(x, float)
    raise PayloadIDError(f"unknown filter {method!r}; choose one of {', '.join(FILTERS)}.")
