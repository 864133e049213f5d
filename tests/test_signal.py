import numpy as np
import pytest

from payloadid.errors import PayloadIDError
from payloadid.recording import Recording
from payloadid.signal import (
    SignalConfig, align_pair, butter_lowpass, central_difference, find_lag, moving_average, prepare, resample, rloess,
)

RATE = 125.0


def test_butterworth_is_zero_phase_and_removes_high_frequencies():
    t = np.arange(0, 20, 1 / RATE)
    slow, fast = np.sin(2 * np.pi * 0.5 * t), 0.3 * np.sin(2 * np.pi * 30 * t)
    y = butter_lowpass((slow + fast)[:, None], RATE, 10.0)[:, 0]
    inner = slice(250, -250)
    assert np.max(np.abs(y[inner] - slow[inner])) < 1e-3  # no delay, no attenuation in the pass band
    with pytest.raises(PayloadIDError, match="cut-off"):
        butter_lowpass(slow[:, None], RATE, 80.0)


def test_butterworth_equals_scipy_sosfiltfilt(rng):
    """The filter keeps its initial conditions between calls; the output is scipy's: to
    1e-11 where it runs in transfer-function form (cut-off at least 2 % of the rate), exactly
    where it runs in second-order sections (below)."""
    import scipy.signal

    for rate, exact in ((RATE, False), (100.0, False), (1000.0, True)):
        sos = scipy.signal.butter(4, 10.0, fs=rate, output="sos")
        for shape in ((2400, 18), (60, 3), (20,)):
            x = rng.standard_normal(shape).cumsum(axis=0)
            ref = scipy.signal.sosfiltfilt(sos, x, axis=0, padlen=min(45, shape[0] - 1))
            out = butter_lowpass(x, rate, 10.0)
            if exact:
                assert np.array_equal(out, ref)
            else:
                assert np.max(np.abs(out - ref)) <= 1e-11 * np.max(np.abs(ref))


def test_moving_average_keeps_lines_and_averages_noise(rng):
    x = np.linspace(0, 1, 200)[:, None]
    assert np.allclose(moving_average(x, 5)[5:-5], x[5:-5])
    noise = rng.standard_normal((5000, 1))
    assert moving_average(noise, 9).std() == pytest.approx(1 / 3, rel=0.1)
    with pytest.raises(PayloadIDError, match="odd"):
        moving_average(x, 4)


def test_rloess_follows_a_curve_and_ignores_outliers(rng):
    t = np.linspace(0, 2 * np.pi, 400)
    clean = np.sin(t)
    y = clean + 0.01 * rng.standard_normal(t.shape)
    y[[50, 120, 300]] += 5.0  # spikes, as from a corrupted sample
    out = rloess(y[:, None], span=25)[:, 0]
    assert np.max(np.abs(out - clean)) < 0.02  # about the noise level, spikes gone
    plain = rloess(y[:, None], span=25, iterations=0)[:, 0]
    assert np.max(np.abs(plain - clean)) > 0.1  # a non-robust local fit is pulled by the spikes


def test_central_difference_is_exact_on_quadratics():
    t = np.arange(50) * 0.01
    x = (3 * t**2 - t + 2)[:, None]
    assert np.allclose(central_difference(x, 0.01)[:, 0], 6 * t - 1)


def _rec(t, q, cur=None):
    cur = np.zeros_like(q) if cur is None else cur
    return Recording(t, {"q": q, "qd": np.gradient(q, t, axis=0), "current": cur}, {"source": "test"})


def _traj(t):
    return np.column_stack([np.sin(0.7 * t + k) + 0.3 * np.sin(2.3 * t * (k + 1)) for k in range(6)])


def test_find_lag_recovers_a_fractional_shift():
    t = np.arange(0, 30, 1 / RATE)
    a = _traj(t)
    b = _traj(t - 0.8437)  # b lags a by 0.8437 s = 105.46 samples
    assert find_lag(a, b) == pytest.approx(0.8437 * RATE, abs=0.05)


def test_align_pair_brings_two_runs_onto_one_clock():
    t = np.arange(0, 30, 1 / RATE)
    u = _rec(t, _traj(t))
    t2 = np.sort(np.arange(0, 31.3, 1 / RATE) + 1e-4 * np.random.default_rng(1).standard_normal(3913))
    lo = _rec(t2, _traj(t2 - 1.3))  # started 1.3 s later, jittered clock
    u2, l2, info = align_pair(u, lo)
    assert info["lag_s"] == pytest.approx(1.3, abs=1e-3)
    assert info["position_rms_rad"] < 1e-3
    assert np.array_equal(u2.t, l2.t)


def test_align_pair_rejects_different_trajectories():
    t = np.arange(0, 30, 1 / RATE)
    other = np.column_stack([np.cos(1.9 * t + 3 * k) for k in range(6)])
    with pytest.raises(PayloadIDError, match="not runs of the same trajectory"):
        align_pair(_rec(t, _traj(t)), _rec(t, other))


def test_resample_fills_dropped_samples():
    t = np.arange(0, 10, 1 / RATE)
    keep = np.ones(len(t), bool)
    keep[[10, 11, 500]] = False
    r = resample(_rec(t[keep], _traj(t[keep])), RATE)
    assert r.n_samples == len(t)
    assert np.allclose(r["q"][keep], _traj(t)[keep], atol=1e-12)  # kept samples unchanged
    assert np.allclose(r["q"], _traj(t), atol=1e-2)  # gaps linearly interpolated


def test_prepare_trims_decimates_and_differentiates():
    t = np.arange(0, 20, 1 / RATE)
    m = prepare(_rec(t, _traj(t)), SignalConfig(trim=1.0))
    assert m.t[0] >= 1.0 and m.t[-1] <= t[-1] - 1.0
    assert m.rate == pytest.approx(RATE / 6)  # 2 x 10 Hz cut-off: every 6th sample at 125 Hz
    # analytic second derivative of _traj
    qdd = np.column_stack([-0.49 * np.sin(0.7 * m.t + k) - 0.3 * (2.3 * (k + 1)) ** 2 * np.sin(2.3 * m.t * (k + 1))
                           for k in range(6)])
    assert np.max(np.abs(m.qdd - qdd)) < 0.05 * np.max(np.abs(qdd))


def test_prepare_names_a_missing_signal():
    t = np.arange(0, 5, 1 / RATE)
    rec = Recording(t, {"q": _traj(t)}, {"source": "run.csv"})
    with pytest.raises(PayloadIDError, match="run.csv has no 'qd'"):
        prepare(rec)


def test_find_lag_of_a_part_of_a_run_inside_a_whole_one():
    """--start / --stop: the kept part of one run is found inside the whole other run (where a
    plain correlation prefers the other run's large excursions)."""
    from payloadid.signal.align import find_lag

    t = np.arange(0, 56, 0.01)
    w = 2 * np.pi / 50 * np.arange(1, 15)
    rng = np.random.default_rng(4)
    coef = rng.standard_normal((14, 6)) / np.arange(1, 15)[:, None]
    path = lambda tt: np.sin(np.outer(tt, w)) @ coef  # noqa: E731
    whole = path(t - 1.18)  # the other run starts 1.18 s later
    for a, b in ((0, 2800), (2800, 5600), (1000, 4000)):
        part = path(t[a:b])
        assert find_lag(part, whole) == pytest.approx(a + 118, abs=0.05)
