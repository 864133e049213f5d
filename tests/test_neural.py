"""The networks: spectral layer against torch.fft, shapes and gradients per model, training
that lowers the loss, checkpoint round trip, ONNX parity, alignment and splits, the shared
estimator contract over both families, and the train / predict / export commands.

The labelled runs here are built by hand (a multi-sine motion and a current that depends
on the mass), not by the twin: what is tested is the learning machinery, not physics."""

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from payloadid.dynamics import Dynamics
from payloadid.errors import PayloadIDError
from payloadid.excitation import ExcitationConfig, design_excitation
from payloadid.identification import REGISTRY, NotFittedError
from payloadid.neural import ESTIMATORS, MODELS, NeuralEstimator, TrainConfig, build_model
from payloadid.neural.data import Normaliser, WindowConfig, make_reference, split_by_recording, windows
from payloadid.neural.estimator import clearly_better, payload_com_warning
from payloadid.neural.spectral import SpectralConv1d
from payloadid.recording.record import Recording
from payloadid.robots import get_robot
from payloadid.sim import Twin, TwinConfig, payload_link

from tests.test_cli_errors import call

# threads=1: the test workers share two cores, and torch's own threads would fight over them
FAST = dict(epochs=6, window=64, hop=16, predict_hop=32, width=8, modes=6, layers=2, patience=50, batch=32, threads=1)
CHEAP = {"fno_ffnn_vk": {"ks": (4,)}}  # the contract test trains two of its networks, not seven


def labelled_run(mass, seed=0, rest=0.0, duration=8.0, rate=50.0, robot="ur5"):
    """Six joints on a multi-sine path (a rest of `rest` s first); current = motion terms +
    mass x a pose-dependent term + noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(0, duration + rest, 1 / rate)
    tm = np.maximum(t - rest, 0.0)
    w = 2 * np.pi / np.array([4.0, 2.0, 8.0 / 3, 8.0, 4.0, 2.0])
    q = 0.5 * np.sin(np.outer(tm, w))
    qd = 0.5 * w * np.cos(np.outer(tm, w)) * (t >= rest)[:, None]
    q[t < rest] = 0.0
    cur = 0.3 * np.cos(q) + 0.1 * qd + mass * (0.4 * np.sin(q + 0.3) + 0.2) + 0.01 * rng.standard_normal(q.shape)
    return Recording(t, {"q": q, "qd": qd, "current": cur}, {"robot": robot, "source": f"run m={mass} s={seed}"})


@pytest.fixture(scope="module")
def runs():
    masses = [0.0, 0.5, 1.0, 1.5, 2.0] * 2
    return [labelled_run(m, seed=k) for k, m in enumerate(masses)], masses


@pytest.fixture(scope="module")
def trained(runs):
    recs, masses = runs
    return ESTIMATORS["fno_ffnn"](**FAST).fit(recs, masses)


def test_spectral_layer_is_the_truncated_fft():
    x = torch.randn(2, 3, 64)
    layer = SpectralConv1d(3, 4, 8)
    spec = torch.fft.rfft(x, dim=-1)[:, :, :8]
    y = torch.einsum("bik,iok->bok", spec, torch.complex(layer.w_re, layer.w_im))
    full = torch.zeros(2, 4, 33, dtype=torch.cfloat)
    full[:, :, :8] = y
    torch.testing.assert_close(layer(x), torch.fft.irfft(full, n=64, dim=-1), atol=1e-5, rtol=1e-4)


def test_spectral_band_above_the_kept_modes_matches_rfft():
    """FADA's extension: modes 8..15 of a window, as the FFT computes them."""
    from payloadid.neural.spectral import SpectralConv1d

    torch.manual_seed(1)
    layer = SpectralConv1d(3, 4, 8, first=8)
    x = torch.randn(2, 3, 64)
    spec = torch.fft.rfft(x, dim=-1)[:, :, 8:16]
    y = torch.einsum("bik,iok->bok", spec, torch.complex(layer.w_re, layer.w_im))
    full = torch.zeros(2, 4, 33, dtype=torch.cfloat)
    full[:, :, 8:16] = y
    torch.testing.assert_close(layer(x), torch.fft.irfft(full, n=64, dim=-1), atol=1e-5, rtol=1e-4)
    assert SpectralConv1d(3, 4, 8, first=40)(x).abs().max() == 0  # above Nyquist: nothing


def test_spectral_layer_time_major_is_the_same_map():
    """forward_time_major (what an exported FNO runs) is forward on time-major input: kept low
    modes, FADA's band above them, a band above Nyquist, and through a Fourier layer."""
    from payloadid.neural.spectral import FourierLayer

    torch.manual_seed(2)
    x = torch.randn(3, 5, 48)  # (batch, channels, time)
    for layer in (SpectralConv1d(5, 4, 8), SpectralConv1d(5, 4, 8, first=8), SpectralConv1d(5, 4, 8, first=30),
                  SpectralConv1d(5, 4, 40)):
        with torch.no_grad():
            torch.testing.assert_close(layer.forward_time_major(x.transpose(1, 2)).transpose(1, 2), layer(x))
    for last in (False, True):
        f = FourierLayer(5, 6, last=last)
        with torch.no_grad():
            torch.testing.assert_close(f.forward_time_major(x.transpose(1, 2)).transpose(1, 2), f(x))
    from payloadid.neural.models.fno import FNOTrunk

    for layers in (1, 3):  # the last layer read through its mean over time alone
        trunk = FNOTrunk(5, 6, 8, layers)
        with torch.no_grad():
            torch.testing.assert_close(trunk.forward_time_major(x.transpose(1, 2)), trunk(x))


def test_pinn_residual_is_zero_for_the_true_parameters():
    """The PINN's physics term: a torque difference made of Y @ theta plus Coulomb and offset
    terms leaves no residual at theta, and a large one at another mass."""
    from payloadid.neural.models.pinn import PINN

    rng = np.random.default_rng(2)
    n, t = 6, 96
    y = rng.standard_normal((1, n, 10, t))
    sg = np.sign(rng.standard_normal((1, n, t)))
    theta = np.array([1.5, 0.05, -0.02, 0.1])
    dtau = np.einsum("bjct,c->bjt", y[:, :, :4], theta) + 0.3 * sg + 0.1
    x = torch.from_numpy(np.concatenate([y.reshape(1, 10 * n, t), dtau, sg], axis=1)).double()
    net = PINN(channels=12 * n, length=t).double()
    for want, small in ((theta, True), (theta * np.array([2.0, 1, 1, 1]), False)):
        net.theta = lambda _x, w=want: torch.from_numpy(w)[None]
        r = float(net.physics_residual(x)[0])
        assert (r < 1e-5) if small else (r > 0.1), (want, r)


def test_pinn_reads_the_size_of_the_torque_difference_and_keeps_its_scale(runs, tmp_path):
    """The mass is in the torque difference's size: the PINN scales each channel by one
    training-set RMS (not by each window's own spread, which divides the mass out), so twice
    the torque difference is another input; the scale is saved with the network."""
    from payloadid.neural.models.pinn import PINN

    rng = np.random.default_rng(3)
    n, t = 6, 64
    net = PINN(channels=12 * n, length=t).eval()
    x = torch.from_numpy(rng.standard_normal((2, 12 * n, t)).astype(np.float32))
    x2 = x.clone()
    x2[:, 10 * n:11 * n] *= 2.0
    with torch.no_grad():
        assert not torch.allclose(net(x), net(x2))
    recs, masses = runs
    est = ESTIMATORS["pinn"](robot="ur5", **{**FAST, "epochs": 2}).fit(recs, masses)
    scale = est.net_.scale.numpy()
    assert np.all(scale > 0) and not np.allclose(scale, 1.0)
    est.save(tmp_path / "pinn.pt")
    back = NeuralEstimator.load(tmp_path / "pinn.pt")
    assert np.array_equal(back.net_.scale.numpy(), scale)
    assert back.predict([recs[3]])[0]["mass_kg"] == pytest.approx(est.predict([recs[3]])[0]["mass_kg"], abs=1e-6)
    old = torch.load(str(tmp_path / "pinn.pt"), weights_only=True)
    del old["state"]["scale"]  # a PINN saved before it had the scale
    torch.save(old, str(tmp_path / "old.pt"))
    with pytest.raises(PayloadIDError, match="does not match this payloadid.s .*retrain it"):
        NeuralEstimator.load(tmp_path / "old.pt")


def test_compensation_starts_at_zero():
    """FADA-FNO + CNN untrained is FADA-FNO: the compensation's output starts at zero."""
    net = build_model("fada_fno_cnn", channels=18, length=64)
    x = torch.randn(3, 18, 64)
    torch.testing.assert_close(net(x), net.base(x))


@pytest.mark.parametrize("name", sorted(MODELS))
def test_model_shapes_and_gradients(name):
    c = 72 if name in ("physics_fno", "pinn") else 18  # physics: 12 channels a joint on six joints
    net = build_model(name, channels=c, length=64)
    x = torch.randn(5, c, 64, requires_grad=True)
    out = net(x)  # (batch, 2): mass and log variance
    assert out.shape == (5, 2)
    out.sum().backward()
    assert x.grad is not None and torch.isfinite(x.grad).all()
    assert all(p.grad is not None for p in net.parameters() if p.requires_grad)


def test_physics_operator_least_squares_recovers_a_known_mass():
    """The least squares inside physics_fno: a torque difference made from Y rows of a known
    payload (plus Coulomb and offset terms) gives back its mass; with noise, it is the mass of
    the full least-squares fit (numpy's, over every joint's rows); a joint that never reverses
    (its sign is its offset) drops out of the Coulomb term instead of breaking the fit, and so
    does one that rests all window."""
    from payloadid.neural.physics import PhysicsFNO

    rng = np.random.default_rng(0)
    n, t = 6, 128
    y = rng.standard_normal((2, n, 10, t))
    sg = np.sign(rng.standard_normal((2, n, t)))
    sg[1, 2] = 1.0  # joint 3 of the second window never reverses
    sg[0, 4] = 0.0  # joint 5 of the first rests all window (sign(0) = 0: a column of zeros)
    theta = np.array([1.7, 0.05, -0.02, 0.1])
    clean = np.einsum("bjct,c->bjt", y[:, :, :4], theta) + 0.3 * sg + 0.1
    for noise in (0.0, 0.5):
        dtau = clean + noise * rng.standard_normal(clean.shape)
        x = torch.from_numpy(np.concatenate([y.reshape(2, 10 * n, t), dtau, sg], axis=1)).float()
        m = PhysicsFNO(channels=12 * n, length=t).least_squares_mass(x).double()
        if noise == 0:
            torch.testing.assert_close(m, torch.full((2,), 1.7, dtype=torch.float64), atol=1e-4, rtol=0)
            continue
        xd = x.double().numpy()
        for k in range(2):
            rows = []
            for j in range(n):
                nuisance = np.zeros((t, 2 * n))
                nuisance[:, j], nuisance[:, n + j] = xd[k, 11 * n + j], 1.0
                rows.append(np.hstack([xd[k, 10 * j:10 * j + 4].T, nuisance]))
            a = np.vstack(rows)
            want = np.linalg.lstsq(a, xd[k, 10 * n:11 * n].reshape(-1), rcond=None)[0][0]
            assert abs(float(m[k]) - want) < 1e-5, (k, float(m[k]), want)
        # weighted: each joint's rows by its weight, as numpy's lstsq on rows scaled by its root
        net = PhysicsFNO(channels=12 * n, length=t)
        w = np.array([0.5, 2.0, 1.0, 4.0, 0.25, 1.5])
        net.joint_w.copy_(torch.from_numpy(w))
        mw = net.least_squares_mass(x).double()
        for k in range(2):
            rows, rhs = [], []
            for j in range(n):
                nuisance = np.zeros((t, 2 * n))
                nuisance[:, j], nuisance[:, n + j] = xd[k, 11 * n + j], 1.0
                rows.append(np.sqrt(w[j]) * np.hstack([xd[k, 10 * j:10 * j + 4].T, nuisance]))
                rhs.append(np.sqrt(w[j]) * xd[k, 10 * n + j])
            want = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0][0]
            assert abs(float(mw[k]) - want) < 1e-5, (k, float(mw[k]), want)


def test_physics_operator_without_its_offset_is_numpys_fit_without_the_offset_columns():
    """With its offset term off (net.offset 0, what choose_offset may pick), each window's least
    squares, the run's and the centred form an exported graph reads are numpy's fit of the
    same rows with a Coulomb term a joint and no offset column; a checkpoint from before the
    choice loads with the offset on."""
    from payloadid.neural.physics import PhysicsFNO

    rng = np.random.default_rng(2)
    n, t, k = 6, 96, 3
    y = rng.standard_normal((k, n, 10, t)) + 0.5  # columns with a mean, which an offset would take
    sg = np.tanh(np.cumsum(rng.standard_normal((k, n, t)), axis=-1) / 3)
    theta = np.array([1.7, 0.05, -0.02, 0.1])
    dtau = np.einsum("bjct,c->bjt", y[:, :, :4], theta) + 0.3 * sg + 0.5 * rng.standard_normal((k, n, t))
    x = torch.from_numpy(np.concatenate([y.reshape(k, 10 * n, t), dtau, sg], axis=1)).float()
    xd = x.double().numpy()
    w = np.array([0.5, 2.0, 1.0, 4.0, 0.25, 1.5])
    net = PhysicsFNO(channels=12 * n, length=t)
    net.joint_w.copy_(torch.from_numpy(w))
    net.offset.fill_(0.0)

    def rows_of(windows):
        rows, rhs = [], []
        for j in range(n):
            cols = np.concatenate([xd[b, 10 * j:10 * j + 4].T for b in windows])
            coulomb = np.zeros((cols.shape[0], n))
            coulomb[:, j] = np.concatenate([xd[b, 11 * n + j] for b in windows])
            rows.append(np.sqrt(w[j]) * np.hstack([cols, coulomb]))
            rhs.append(np.sqrt(w[j]) * np.concatenate([xd[b, 10 * n + j] for b in windows]))
        return np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0][0]

    with torch.no_grad():
        own = net.least_squares_mass(x).double().numpy()
        np.testing.assert_allclose(own, [rows_of([b]) for b in range(k)], atol=1e-5)
        assert net.run_least_squares(x)[0] == pytest.approx(rows_of(range(k)), abs=1e-5)
        torch.testing.assert_close(net.least_squares_mass_centred(x), net.least_squares_mass(x), rtol=1e-6, atol=1e-6)
        net.offset.fill_(1.0)
        assert np.max(np.abs(net.least_squares_mass(x).double().numpy() - own)) > 1e-3  # the offset takes a part
    state = {key: v for key, v in net.state_dict().items() if key != "offset"}  # a checkpoint from before
    old = PhysicsFNO(channels=12 * n, length=t)
    old.offset.fill_(0.0)
    old.load_state_dict(state)
    assert float(old.offset) == 1.0


def test_physics_fno_chooses_its_offset_on_the_training_runs(twin_runs, tmp_path):
    """Runs whose currents carry an offset of their own (a sensor offset that differs from run to
    run, added here by hand): read without an offset a joint, the training runs left out one at
    a time miss their masses by far more than with one, so training keeps the offset, and says
    so in its summary; on the twin's own runs it keeps it only where it clearly helps."""
    recs, masses = twin_runs
    rng = np.random.default_rng(0)

    def offset(rec, a):  # every current signal moved by a (A, per joint) for the whole run
        currents = ("current", "control_current", "current_target")
        return Recording(rec.t, {s: v + a if s in currents else v for s, v in rec.signals.items()}, dict(rec.meta), [])

    shifted = [offset(r, rng.uniform(-0.05, 0.05, r.dof)) if k else r for k, r in enumerate(recs)]
    settings = dict(robot="ur5", **{**FAST, "epochs": 1})
    est = ESTIMATORS["physics_fno"](**settings).fit(shifted, masses)
    ls = est.summary_["least_squares"]
    assert ls["offset"] is True and est.net_.offset.item() == 1.0
    assert ls["press_kg"]["without"] > 3 * ls["press_kg"]["with offset"]
    plain = ESTIMATORS["physics_fno"](**settings).fit(recs, masses).summary_["least_squares"]
    # kept only where it lowers the runs' squared error by more than its standard error
    assert plain["offset"] == (plain["gain_kg2"] > plain["gain_se_kg2"])
    assert ls["gain_kg2"] > ls["gain_se_kg2"] > 0
    # through a calibration, the offset as the calibration chose it; without one, the training's
    scales = [1.0 if x is None else x for x in est.summary_["drive_scales"]]
    for nuisance, want in (("none", 0.0), ("offset", 1.0)):
        est.use_calibration(replace(ur5_calibration(scales), nuisance=nuisance))
        assert est.net_.offset.item() == want
    est.use_calibration(replace(ur5_calibration(scales), nuisance="none"))
    back = NeuralEstimator.load(est.save(tmp_path / "m.pt") or tmp_path / "m.pt")
    assert back.net_.offset.item() == 1.0 and back.least_squares_terms_["offset"] is True
    assert est.use_calibration(None).net_.offset.item() == 1.0


def test_physics_fno_reads_the_torque_with_its_training_runs_braking_ratios(twin_runs):
    """A drive whose torque per ampere is b x larger where the current brakes (built here): trained
    on its runs, physics_fno finds b (against the same training on the twin's runs) and reads
    the torque with it, so its least squares reads a run as the twin's own network does; with
    one torque per ampere (a checkpoint from before) the least squares reads it otherwise."""
    recs, masses = twin_runs
    settings = dict(robot="ur5", **{**FAST, "epochs": 1})
    plain = ESTIMATORS["physics_fno"](**settings).fit(recs, masses)
    b = np.array([1.15, 1.1, 1.2, 1.05, 1.0, 1.0])
    currents = ("current", "control_current", "current_target")

    def braking_stronger(rec):  # where current x velocity < 0, b x the torque per ampere: 1 / b x the current
        qd = rec.signals["qd"]
        sig = {s: np.where(v * qd < 0, v / b, v) if s in currents else v for s, v in rec.signals.items()}
        return Recording(rec.t, sig, dict(rec.meta), [])

    other = [braking_stronger(r) for r in recs]
    est = ESTIMATORS["physics_fno"](**settings).fit(other, masses)
    found = np.array([np.nan if r is None else r for r in plain.summary_["drive_braking_ratios"]], float)
    known = np.isfinite(found)
    assert known[:2].all()  # the joints the payload loads most; the wrists' ratios the 2 kg run hardly tells
    np.testing.assert_allclose(est.braking_[:2] / found[:2], b[:2], rtol=0.05)
    np.testing.assert_allclose(est.summary_["braking_ratios_read"], est.braking_)

    def run_ls(e, rec):
        with torch.no_grad():
            return e.net_.run_least_squares(torch.from_numpy(e._run_windows(rec)))[0]

    est.net_.joint_w.copy_(plain.net_.joint_w)  # the same fit on both
    est.net_.offset.copy_(plain.net_.offset)
    want = run_ls(plain, recs[5])
    got = run_ls(est, other[5])
    est.braking_ = np.ones(6)
    old = run_ls(est, other[5])
    # 45 g off at 2 kg where the braking drive's wrists leave their ratios at 1 (the twin's runs find
    # 1.07 and 1.13 there), 184 g with one torque per ampere
    assert abs(got - want) < 0.03 * want
    assert abs(old - want) > 3 * abs(got - want)


def test_physics_operator_reads_a_run_by_one_least_squares_over_all_its_windows():
    """A run's least squares (run_least_squares) is numpy's fit of every window's rows
    stacked, each joint's weighted, with one offset and one Coulomb term a joint for the whole
    run, where each window's own (least_squares_mass; their mean, run_least_squares' second
    value) has its own: on windows whose offsets differ the two differ, and the run's is exact."""
    from payloadid.neural.physics import PhysicsFNO

    rng = np.random.default_rng(1)
    n, t, k = 6, 96, 5
    y = rng.standard_normal((k, n, 10, t)) * np.arange(1, k + 1)[:, None, None, None]  # excited unalike
    sg = np.sign(rng.standard_normal((k, n, t)))
    theta = np.array([1.7, 0.05, -0.02, 0.1])
    drift = 0.2 * np.arange(k)[:, None, None]  # an offset that moves from window to window
    dtau = np.einsum("bjct,c->bjt", y[:, :, :4], theta) + 0.3 * sg + drift + 0.5 * rng.standard_normal((k, n, t))
    x = torch.from_numpy(np.concatenate([y.reshape(k, 10 * n, t), dtau, sg], axis=1)).float()
    net = PhysicsFNO(channels=12 * n, length=t)
    w = np.array([0.5, 2.0, 1.0, 4.0, 0.25, 1.5])
    net.joint_w.copy_(torch.from_numpy(w))
    xd = x.double().numpy()
    rows, rhs = [], []
    for j in range(n):
        cols = np.concatenate([xd[b, 10 * j:10 * j + 4].T for b in range(k)])  # (k t, 4): the windows one after another
        nuisance = np.zeros((k * t, 2 * n))
        nuisance[:, j] = np.concatenate([xd[b, 11 * n + j] for b in range(k)])
        nuisance[:, n + j] = 1.0
        rows.append(np.sqrt(w[j]) * np.hstack([cols, nuisance]))
        rhs.append(np.sqrt(w[j]) * np.concatenate([xd[b, 10 * n + j] for b in range(k)]))
    want = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0][0]
    run, windows = net.run_least_squares(x, chunk=2)  # chunks summed alike
    assert run == pytest.approx(want, abs=1e-5)
    # each joint left out in turn: the same fit on the other joints' rows
    dropped = net.run_least_squares_without_each_joint(x, chunk=2)
    for j in range(n):
        a = np.vstack([r for i, r in enumerate(rows) if i != j])
        b = np.concatenate([r for i, r in enumerate(rhs) if i != j])
        assert dropped[j] == pytest.approx(np.linalg.lstsq(a, b, rcond=None)[0][0], abs=1e-5)
    per_window = net.least_squares_mass(x).double()
    assert windows == pytest.approx(float(per_window.mean()), abs=1e-6)
    assert abs(windows - want) > 1e-4  # each window's own offsets: another fit


def test_physics_operator_weighs_each_joint_by_its_residual_variance():
    """The weights physics_fno's least squares takes from its training windows: each joint's
    residual variance of each window's own fit, against numpy's lstsq residuals, for joints
    of different noise (one of them at rest all of one window); the weights are their
    inverses. The residual sample by sample (what predict moves through the network for an
    unloaded run's noise) is numpy's too."""
    from payloadid.neural.physics import PhysicsFNO, joint_residual_variance, joint_weights, least_squares_residual

    rng = np.random.default_rng(1)
    n, t, b = 6, 128, 5
    y = rng.standard_normal((b, n, 10, t))
    sg = np.sign(rng.standard_normal((b, n, t)))
    sg[1, 2], sg[0, 4] = 1.0, 0.0
    noise = np.array([0.5, 0.1, 0.2, 0.05, 0.3, 1.0])
    clean = np.einsum("bjct,c->bjt", y[:, :, :4], np.array([1.7, 0.05, -0.02, 0.1])) + 0.3 * sg + 0.1
    dtau = clean + noise[None, :, None] * rng.standard_normal(clean.shape)
    x = torch.from_numpy(np.concatenate([y.reshape(b, 10 * n, t), dtau, sg], axis=1))
    net = PhysicsFNO(channels=12 * n, length=t)
    got = joint_residual_variance(net, x, chunk=2).numpy()
    residual = least_squares_residual(x)  # (windows, joints, time)
    total = np.zeros(n)
    for k in range(b):
        rows = []
        for j in range(n):
            nuisance = np.zeros((t, 2 * n))
            nuisance[:, j], nuisance[:, n + j] = sg[k, j], 1.0
            rows.append(np.hstack([y[k, j, :4].T, nuisance]))
        a, rhs = np.vstack(rows), dtau[k].reshape(-1)
        want = (rhs - a @ np.linalg.lstsq(a, rhs, rcond=None)[0]).reshape(n, t)
        np.testing.assert_allclose(residual[k], want, atol=1e-9)
        total += (want ** 2).sum(1)
    np.testing.assert_allclose(got, total / (b * t), rtol=1e-9)
    w = joint_weights(torch.from_numpy(got)).numpy()
    np.testing.assert_allclose(w / w[0], got[0] / got, rtol=1e-9)  # weighted least squares
    assert abs(w.mean() - 1.0) < 1e-12


def test_training_inputs_prepared_once_give_what_forward_gives():
    """Training computes physics_fno's weightless parts once (prepared, in chunks); the
    network on them is the network on the windows, and a model without them gets its x."""
    from payloadid.neural.estimator import prepared, run

    torch.manual_seed(0)
    net = build_model("physics_fno", channels=72, length=64)
    with torch.no_grad():
        net.head.net[-1].weight.normal_()  # a correction that is not zero, so the trunk's input counts
    x = torch.randn(7, 72, 64)
    parts = prepared(net, x, chunk=3)
    assert [p.shape[0] for p in parts] == [7, 7]
    with torch.no_grad():
        torch.testing.assert_close(run(net, parts), net(x))
        torch.testing.assert_close(run(net, tuple(p[2:5] for p in parts)), net(x[2:5]))
    plain = build_model("fno", channels=18, length=64)
    x18 = torch.randn(4, 18, 64)
    assert prepared(plain, x18, chunk=2)[0] is x18
    with torch.no_grad():
        torch.testing.assert_close(run(plain, (x18,)), plain(x18))


def test_physics_fno_corrects_from_the_window_averaged_down_to_four_samples_a_mode(tmp_path):
    """The correction's FNO reads each channel, scaled by its spread, averaged over `pool`
    samples; with pool_all (what the estimator builds now) the least squares and the spread
    read that averaged window too, without it (a checkpoint from before) every sample. The
    estimator picks pool so the FNO sees 4 samples a kept mode, and a network built without
    it (an older checkpoint still) reads every sample."""
    from payloadid.neural.physics import joint_residual_variance, trunk_pool

    assert trunk_pool(512, 16) == 8 and trunk_pool(512, 32) == 4 and trunk_pool(48, 16) == 1
    extra = ESTIMATORS["physics_fno"](window=256, modes=8)._model_extra(Normaliser(0.0, 1.0))
    assert extra["pool"] == 8 and extra["pool_all"] is True
    assert not {"pool", "pool_all"} & set(ESTIMATORS["pinn"]()._model_extra(Normaliser(0.0, 1.0)))
    import warnings

    import onnxruntime as ort

    x = torch.randn(3, 72, 64)
    for pool_all in (False, True):
        torch.manual_seed(0)
        net = build_model("physics_fno", channels=72, length=64, modes=4, pool=4, pool_all=pool_all)
        with torch.no_grad():
            net.head.net[-1].weight.normal_()
        rows = x.reshape(3, 72, 16, 4).mean(-1) if pool_all else x  # (batch, channels, time / 4) or every sample
        by_hand = rows / (rows.std(dim=-1, keepdim=True) + 1e-6)
        if not pool_all:
            by_hand = by_hand.reshape(3, 72, 16, 4).mean(-1)
        m_ls, got = net.prepare(x)
        torch.testing.assert_close(got, by_hand)
        torch.testing.assert_close(net.rows(x), rows)
        torch.testing.assert_close(m_ls, net.least_squares_mass(rows))
        torch.testing.assert_close(joint_residual_variance(net, x),  # the weights are those of the rows it fits
                                   joint_residual_variance(build_model("physics_fno", channels=72, length=64), rows))
        with torch.no_grad():
            torch.testing.assert_close(net(x), net.forward_prepared(m_ls, by_hand))
        with warnings.catch_warnings():  # the pooled graph exports and ONNX Runtime gives the same answer
            warnings.simplefilter("ignore")
            torch.onnx.export(net.eval(), (x,), str(tmp_path / "p.onnx"), input_names=["x"],
                              dynamic_axes={"x": {0: "batch"}}, dynamo=False)
        got_onnx = ort.InferenceSession(str(tmp_path / "p.onnx"), providers=["CPUExecutionProvider"]).run(
            None, {"x": x.numpy()})[0]
        with torch.no_grad():
            np.testing.assert_allclose(got_onnx, net(x).numpy(), atol=1e-5)
    plain = build_model("physics_fno", channels=72, length=64)
    assert plain.pool == 1 and not plain.pool_all
    with pytest.raises(PayloadIDError, match="cannot average 64 samples"):
        build_model("physics_fno", channels=72, length=64, pool=64)


def test_physics_fno_exports_the_same_function_in_a_faster_layout(tmp_path):
    """forward_export (the graph export_onnx writes: channels averaged before they are scaled,
    the FNO time-major, the offsets out of the least squares by the columns' sums) gives
    forward's outputs, also for a joint that never reverses and one at rest all window (and the
    least squares for one whose sign(qd) is nearly constant: it drops out as in forward's), and
    for a pool that does not divide the window; ONNX Runtime on the exported graph gives the
    trained form's forward."""
    import warnings

    import onnxruntime as ort

    from payloadid.neural.estimator import ExportedNetwork, deployed_forward

    rng = np.random.default_rng(3)
    n = 6
    for length, modes, pool, pool_all in ((128, 8, 4, False), (100, 4, 6, False), (128, 8, 4, True),
                                          (100, 4, 6, True)):
        torch.manual_seed(0)
        net = build_model("physics_fno", channels=12 * n, length=length, modes=modes, width=8, layers=2,
                          pool=pool, pool_all=pool_all).eval()
        with torch.no_grad():
            net.head.net[-1].weight.normal_()  # untrained, the correction is zero: make it count
            net.ls_scale.fill_(1.1)
            net.joint_w.copy_(torch.from_numpy(rng.uniform(0.5, 2.0, n)))
        y = 3 * rng.standard_normal((4, n, 10, length)) + 1
        sg = np.tanh(np.cumsum(rng.standard_normal((4, n, length)), axis=-1) / 3)
        sg[1, 2] = 1.0  # joint 3 of the second window never reverses
        sg[0, 4] = 0.0  # joint 5 of the first rests all window
        dtau = np.einsum("bjct,c->bjt", y[:, :, :4], [1.7, 0.05, -0.02, 0.1]) + 0.3 * sg + 0.1
        dtau += 0.2 * rng.standard_normal(dtau.shape)
        x = torch.from_numpy(np.concatenate([y.reshape(4, 10 * n, length), dtau, sg], axis=1)).float()
        with torch.no_grad():
            torch.testing.assert_close(net.least_squares_mass_centred(x), net.least_squares_mass(x),
                                       rtol=1e-6, atol=1e-7)
            near = x.clone()  # joint 2 of the third window turns near zero, not through it: its sign(qd)
            near[2, 11 * n + 1] = torch.tanh(5.0 + torch.rand(length))  # is nearly the offset's column
            torch.testing.assert_close(net.least_squares_mass_centred(near), net.least_squares_mass(near),
                                       rtol=1e-6, atol=1e-7)
            want = net(x)
            torch.testing.assert_close(net.export_channels(net.rows(x)), net.prepare(x)[1].transpose(1, 2),
                                       rtol=1e-5, atol=1e-6)
            torch.testing.assert_close(net.forward_export(x), want, rtol=1e-5, atol=1e-6)
            torch.testing.assert_close(deployed_forward(net, x), want, rtol=1e-5, atol=1e-6)
            # the deployed graph's mass and log variance, the line and normalisation folded in
            for correct in (True, False):
                net.correct = correct
                mass, log_var = net.export_mass(x, 1.3, 0.7)
                out = net(x)
                torch.testing.assert_close(mass, out[:, 0] * 0.7 + 1.3, rtol=1e-5, atol=1e-6)
                torch.testing.assert_close(log_var, out[:, 1], rtol=1e-5, atol=1e-6)
            net.correct = True

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(ExportedNetwork(net).eval(), (x,), str(tmp_path / "e.onnx"), input_names=["x"],
                          dynamic_axes={"x": {0: "batch"}}, dynamo=False)
    got = ort.InferenceSession(str(tmp_path / "e.onnx"), providers=["CPUExecutionProvider"]).run(
        None, {"x": x.numpy()})[0]
    np.testing.assert_allclose(got, want.numpy(), rtol=1e-5, atol=1e-5)
    assert deployed_forward(build_model("ffnn", channels=6, length=16), torch.zeros(1, 6, 16)).shape == (1, 2)


def test_training_lowers_the_loss_and_predicts(trained, runs):
    h = trained.history_
    assert h[-1]["train_mse"] < 0.5 * h[0]["train_mse"]
    out = trained.predict([labelled_run(1.25, seed=99)])
    assert out[0]["mass_std_kg"] > 0 and np.isfinite(out[0]["mass_kg"])
    assert trained.summary_["validation_recordings"] == 2 and trained.summary_["load_range_kg"] == [0.0, 2.0]
    held = trained.summary_["validation_masses_kg"]  # one inner load, both of its runs
    assert trained.summary_["validation"] == "loads" and len(held) == 1 and 0.0 < held[0] < 2.0


def test_a_raw_signal_network_says_when_it_cannot_tell_a_moment_from_a_mass(trained, runs):
    """Trained at one centre of mass (or none given), a network on raw signals takes part of a
    payload's moment for mass: every prediction says so; training payloads spread apart, or a
    model that reads the payload regressor, do not."""
    recs, masses = runs
    test = labelled_run(1.25, seed=98)
    assert trained.summary_["payload_com_m"] is None  # these runs carry no payload in their meta
    assert any("centres of mass are not known" in w for w in trained.predict([test])[0]["warnings"])
    one = [None if m == 0 else (0.0, 0.0, 0.05 + 0.002 * k) for k, m in enumerate(masses)]
    est = ESTIMATORS["ffnn"](**FAST).fit(recs, masses, coms=one)
    assert est.summary_["payload_com_m"] == pytest.approx([0.0, 0.0, 0.06])  # loaded runs 1-4 and 6-9
    assert est.summary_["payload_com_spread_m"] == pytest.approx(0.008)  # runs 1 and 9, 8 mm from the mean
    warned = [w for w in est.predict([test])[0]["warnings"] if "centre of mass" in w]
    assert len(warned) == 1 and "at (0, 0, 60) mm, within 8 mm" in warned[0]
    apart = [None if m == 0 else (0.0, 0.03 * (k % 3), 0.05) for k, m in enumerate(masses)]
    est = ESTIMATORS["ffnn"](**FAST).fit(recs, masses, coms=apart)
    assert not [w for w in est.predict([test])[0]["warnings"] if "centre of mass" in w]
    assert payload_com_warning({"payload_com_m": None}, "physics_fno") == []
    assert payload_com_warning({"payload_com_m": None}, "pinn") == []


def test_split_is_by_recording():
    tr, va = split_by_recording(10, 0.2, 3)
    assert len(va) == 2 and not set(tr) & set(va) and sorted([*tr, *va]) == list(range(10))


@pytest.mark.parametrize("reps", [1, 2, 3])
def test_split_by_load_holds_out_every_run_of_inner_loads(reps):
    """The held-out runs are unseen loads, as the ones a user identifies: no held-out mass is
    trained on, training keeps the lightest and the heaviest load, and the held-out loads
    are spread over the range (at a quarter and three quarters of it for two)."""
    masses = np.repeat(np.arange(0.0, 4.01, 0.5), reps)  # seed2-ur5: 9 loads x reps runs
    tr, va = split_by_recording(masses.size, 0.2, 0, masses)
    assert sorted([*tr, *va]) == list(range(masses.size)) and len(va) >= round(0.2 * masses.size)
    assert not set(masses[va]) & set(masses[tr])
    assert masses[tr].min() == 0.0 and masses[tr].max() == 4.0
    assert sorted(set(masses[va])) == [1.0, 3.0]
    # variable K's three load ranges (cut at a third and two thirds): one held-out load in each
    _, va3 = split_by_recording(masses.size, 0.2, 0, masses, min_loads=3)
    assert sorted(set(masses[va3])) == [1.0, 2.0, 3.0]
    assert np.searchsorted(np.quantile(masses, [1 / 3, 2 / 3]), [1.0, 2.0, 3.0], side="right").tolist() == [0, 1, 2]
    two = np.array([0.0, 2.0] * 3)  # two loads: nothing between them to hold out, runs at random
    tr2, va2 = split_by_recording(two.size, 0.2, 0, two)
    assert len(va2) == 1 and len(tr2) == 5


def test_windows_are_cut_at_the_same_phase_after_a_rest():
    win = WindowConfig(length=64, hop=16)
    ref = make_reference(labelled_run(1.0), win)
    a = windows(ref, labelled_run(1.0, seed=5), ("q", "qd", "current"), 64)
    b = windows(ref, labelled_run(1.0, seed=5, rest=1.3), ("q", "qd", "current"), 64)
    n = min(len(a), len(b))
    np.testing.assert_allclose(a[:n, :12], b[:n, :12], atol=2e-3)  # positions and velocities line up


def test_output_fit_inverts_the_networks_line_on_its_training_loads():
    """The trained network's mass is read through the line of its own outputs against the
    training masses (a calibration line pred = c + d truth, inverted): it recovers a known
    line, and is the identity with fewer than three loads, a slope off by more than 2x, or a
    line within the scatter of the run means."""
    from payloadid.neural.estimator import output_fit

    rng = np.random.default_rng(0)
    truth = np.repeat(np.arange(0.0, 4.01, 0.5), 2)
    pred = 0.004 + 0.997 * truth + 1e-4 * rng.standard_normal(truth.size)
    a, b = output_fit(pred, truth)
    np.testing.assert_allclose(a + b * pred, truth, atol=5e-4)
    assert b == pytest.approx(1 / 0.997, abs=1e-3) and a == pytest.approx(-0.004 / 0.997, abs=3e-4)
    assert output_fit(pred[:4], truth[:4]) == (0.0, 1.0)  # loads 0 and 0.5 only
    assert output_fit(0.1 * truth + 1.0, truth) == (0.0, 1.0)  # the network has not learned the mass
    # the same line under run means that scatter by 0.1 kg: not told from the identity, not taken
    assert output_fit(0.004 + 0.997 * truth + 0.1 * rng.standard_normal(truth.size), truth) == (0.0, 1.0)
    # five runs that read 1 kg low with a slope of 0.95 but scatter by 0.65 kg (the seed-1 suite's
    # polishing runs): not taken either; the same with 1e-3 kg of scatter is
    few = np.array([0.0, 5.0, 10.0, 15.0, 20.0])
    off = np.array([0.4, -0.9, 0.7, -0.2, 0.3])
    assert output_fit(0.97 + 0.95 * few + 0.8 * off, few) == (0.0, 1.0)
    assert output_fit(0.97 + 0.95 * few + 1e-3 * off, few) != (0.0, 1.0)


def test_the_output_line_is_fitted_on_the_windows_predict_reads_and_travels_with_the_model(trained, runs, tmp_path):
    """The line is fitted on each training run's windows every predict_hop samples, the ones
    predict averages (a subset of windows has a bias of its own: every run shares the
    trajectory); it is applied by predict, kept in the checkpoint (one from before it reads
    as trained) and inside the exported graph."""
    from payloadid.neural.estimator import _Deployed

    recs, masses = runs
    _, _, xs, _ = trained._training_windows(recs, np.asarray(masses), trained.window_, "ur5", None)
    step = trained.predict_hop // trained.hop
    for k in (0, 3):
        np.testing.assert_array_equal(xs[k][::step], trained._run_windows(recs[k]))
    a, b = trained.output_fit_
    assert (a, b) != (0.0, 1.0)
    # what predict reads on the example runs lies on the line of slope 1 through 0: the line was
    # fitted on exactly those means
    np.testing.assert_allclose(np.polyfit(masses, [r["mass_kg"] for r in trained.predict(recs)], 1), [1.0, 0.0],
                               atol=1e-6)
    run = labelled_run(0.7, seed=42)
    w = trained._run_windows(run)
    with torch.no_grad():
        deployed = float(_Deployed(trained).eval()(torch.from_numpy(w))[0].mean())
    got = trained.predict([run])[0]["mass_kg"]
    assert deployed == pytest.approx(got, abs=1e-5)
    ck = trained.checkpoint()
    assert ck["output_fit"] == [a, b]
    del ck["output_fit"]
    torch.save(ck, str(tmp_path / "old.pt"))
    old = NeuralEstimator.load(tmp_path / "old.pt")
    assert old.output_fit_ == (0.0, 1.0)
    assert old.predict([run])[0]["mass_kg"] == pytest.approx((got - a) / b, abs=1e-5)


def test_checkpoint_round_trip_and_onnx_parity(trained, tmp_path):
    p = tmp_path / "m.pt"
    trained.save(p)
    back = NeuralEstimator.load(p)
    run = labelled_run(0.7, seed=42)
    a, b = trained.predict([run])[0], back.predict([run])[0]
    assert a["mass_kg"] == pytest.approx(b["mass_kg"], abs=1e-6) and back.model_name == "fno_ffnn"
    assert back.get_params() == trained.get_params()
    diff = back.export_onnx(tmp_path / "m.onnx")
    assert diff < 1e-4
    # the deployed model's latency (the benchmark's "ONNX ms a window"): one window in that graph
    assert 0 < back.graph_latency(run, reps=5) < 1.0


def test_the_exported_graph_reads_one_runs_windows_as_predict_reads_the_run(trained, twin_runs, tmp_path):
    """Given one run's windows (graph_input) as a batch, the graph exported with run_outputs
    gives as run_mass and run_mass_std predict's mass and std of that run: for physics_fno its least squares over all the
    windows at once (with the offset a joint and without), which the mean of the windows'
    masses is not; for a raw-signal network the windows' mean."""
    import onnxruntime as ort

    from payloadid.neural.estimator import GRAPH_OUTPUTS

    recs, masses = twin_runs
    pf = ESTIMATORS["physics_fno"](robot="ur5", **{**FAST, "epochs": 1}).fit(recs, masses)
    cases = [(pf, recs[4], 1.0), (pf, recs[4], 0.0), (trained, labelled_run(0.7, seed=42), None)]
    for k, (est, run, offset) in enumerate(cases):
        if offset is not None:
            est.net_.offset.fill_(offset)
        assert est.export_onnx(tmp_path / f"g{k}.onnx", run_outputs=True) < 1e-4
        sess = ort.InferenceSession(str(tmp_path / f"g{k}.onnx"), providers=["CPUExecutionProvider"])
        assert [o.name for o in sess.get_outputs()] == list(GRAPH_OUTPUTS)
        x = est.graph_input(run)
        mass, std, run_mass, run_std = sess.run(None, {"x": x})
        row = est.predict([run])[0]
        assert mass.shape == std.shape == (x.shape[0],) and run_mass.shape == run_std.shape == (1,)
        assert run_mass[0] == pytest.approx(row["mass_kg"], abs=2e-5)
        assert run_std[0] == pytest.approx(row["mass_std_kg"], rel=1e-4)
        if est is pf:  # the run's least squares is not its windows' mean
            assert abs(mass.mean() - row["mass_kg"]) > 1e-4
        else:
            assert run_mass[0] == pytest.approx(mass.mean(), abs=1e-6)
        # without run_outputs (the default), the window's graph alone, with the same windows' outputs
        est.export_onnx(tmp_path / f"w{k}.onnx")
        plain = ort.InferenceSession(str(tmp_path / f"w{k}.onnx"), providers=["CPUExecutionProvider"])
        assert [o.name for o in plain.get_outputs()] == list(GRAPH_OUTPUTS[:2])
        for got, want in zip(plain.run(None, {"x": x}), (mass, std)):
            np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-7)


def test_export_leaves_a_batchnorm_network_in_eval_mode(runs, tmp_path):
    """torch.onnx.export puts back the training mode it found: the FCN's BatchNorm must not be
    left training (its parity would compare against batch statistics, and later predictions
    would move)."""
    recs, masses = runs
    est = ESTIMATORS["fcn"](**FAST).fit(recs[:5], masses[:5])
    before = est.predict([recs[1]])[0]["mass_kg"]
    assert est.export_onnx(tmp_path / "f.onnx") < 1e-4
    assert not est.net_.training and est.predict([recs[1]])[0]["mass_kg"] == before


def test_predict_refuses_what_it_was_not_trained_on(trained):
    short = labelled_run(1.0, duration=1.0)
    with pytest.raises(PayloadIDError, match="too short|does not overlap|moves for"):
        trained.predict([short])
    other = labelled_run(1.0)
    other.signals["current"][5, 2] = np.nan
    with pytest.raises(PayloadIDError, match="NaN"):
        trained.predict([other])
    no_current = Recording(other.t, {"q": other.signals["q"], "qd": other.signals["qd"]}, {"robot": "ur5"})
    with pytest.raises(PayloadIDError, match="lacks signal"):
        trained.predict([no_current])
    with pytest.raises(PayloadIDError, match="trained on 'ur5'"):
        trained.predict([labelled_run(1.0, robot="ur10e")])
    out = trained.predict([labelled_run(6.0)])[0]
    assert any("outside the trained load range" in w for w in out["warnings"])


def _classical_pair():
    spec = get_robot("ur5")
    traj = design_excitation(Dynamics(spec), ExcitationConfig(maxiter=10)).trajectory
    twin = Twin(spec, TwinConfig.ideal(), seed=0)
    return twin.run(traj, payload_link(2.0, com=(0.01, -0.02, 0.06)), run=1), twin.run(traj, None, run=0)


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_shared_estimator_contract(name, runs, tmp_path):
    """One contract for both families: settings, clone, fit returns self, learned '_' values,
    result() as JSON, save / load."""
    from sklearn.base import clone

    cls = REGISTRY[name]
    est = cls(**({**FAST, **CHEAP.get(name, {})} if cls.family == "neural" else {}))
    assert est.method == name and cls.family in ("classical", "neural")
    params = est.get_params()
    assert set(params) == set(cls._param_names())
    twin = clone(est)
    assert type(twin) is cls and twin.get_params() == params and twin is not est
    with pytest.raises(PayloadIDError, match="no setting"):
        est.set_params(colour="red")
    with pytest.raises(NotFittedError):
        est.result()
    assert not any(k.endswith("_") and not k.startswith("_") for k in vars(est))
    if cls.family == "neural":
        recs, masses = runs
        assert est.fit(recs, masses) is est
        est.predict([recs[0]])
    else:
        loaded, unloaded = _classical_pair()
        assert est.fit(loaded, unloaded) is est
    learned = est.learned()
    assert learned and all(k.endswith("_") for k in learned)
    out = json.loads(json.dumps(est.result()))
    assert out["method"] == name
    p = tmp_path / ("m.pt" if cls.family == "neural" else "m.json")
    est.save(p)
    back = (NeuralEstimator.load(p) if cls.family == "neural" else cls.load(p))
    assert type(back) is cls
    if cls.family == "classical":
        assert back.mass_ == pytest.approx(est.mass_)
    assert json.loads(json.dumps(back.result()))["method"] == name


def _labelled_folder(tmp_path, runs):
    """The labelled runs as files in a folder with labels.csv (what `train --data` reads)."""
    recs, masses = runs
    folder = tmp_path / "runs"
    folder.mkdir()
    lines = ["file,mass_kg"]
    for k, (r, m) in enumerate(zip(recs, masses)):
        r.write_parquet(folder / f"run{k}.parquet")
        lines.append(f"run{k}.parquet,{m}")
    (folder / "labels.csv").write_text("\n".join(lines) + "\n")
    return folder


def test_cli_train_predict_export_on_a_labelled_folder(tmp_path, runs):
    folder = _labelled_folder(tmp_path, runs)
    ck = tmp_path / "m.pt"
    args = ["train", "--robot", "ur5", "--data", str(folder), "--out", str(ck)]
    for k, v in FAST.items():
        if k not in ("predict_hop", "threads"):
            args += [f"--{k}", str(v)]
    code, out, err = call(*args)
    assert code == 0, err
    assert "held out: 1 kg" in " ".join(out.split())  # both runs of the inner load, named
    best = NeuralEstimator.load(ck).summary_["best_epoch"]
    assert best >= 1 and f"(normalised) at epoch {best}," in " ".join(out.split())  # a random start is no candidate
    a, b = NeuralEstimator.load(ck).output_fit_  # the output's line, said
    assert f"mass read as {a * 1e3:+.1f} g + {b:.4f} x the output" in " ".join(out.split())
    assert "(calibrated on the held-out recordings)" in " ".join(out.split())  # a trained epoch won
    assert ck.is_file() and ck.with_suffix(".loss.png").stat().st_size > 1000
    assert "centre" not in out  # physics_fno (the default) reads the moment apart
    code, out, err = call(*[str(tmp_path / "ffnn.pt") if a == str(ck) else a for a in args], "--model", "ffnn")
    assert code == 0 and "warning: the training payloads' centres of mass are not known" in " ".join(out.split())
    code, _, err = call(*args, "--validation", "half")
    assert code == 2 and "validation must be loads or recordings" in err and len(err.strip().splitlines()) == 1
    test = tmp_path / "test.parquet"
    labelled_run(1.2, seed=77).write_parquet(test)
    code, out, err = call("predict", "--model", str(ck), str(test), "--json")
    assert code == 0, err
    row = json.loads(out.strip().splitlines()[-1])
    assert set(row) >= {"file", "mass_kg", "mass_std_kg", "model", "warnings"}
    code, out, err = call("predict", "--model", str(ck), "--robot", "ur10e", str(test))
    assert code == 2 and "trained on robot 'ur5'" in err
    code, out, err = call("export", "--model", str(ck), "--onnx", str(tmp_path / "m.onnx"))
    assert code == 0 and "largest difference" in " ".join(out.split()) and "run_mass" not in out
    code, out, err = call("export", "--model", str(ck), "--onnx", str(tmp_path / "r.onnx"), "--run-outputs")
    assert code == 0 and "run_mass and run_mass_std" in " ".join(out.split())
    for labels, needle in (("file,mass_kg\nmissing.parquet,1.0\n", "missing.parquet"),
                           ("file,mass_kg\nrun0.parquet,heavy\n", "must be numbers"),
                           ("file,mass_kg\nrun0.parquet,0\nrun0.parquet,1.5\n",
                            "line 3: file 'run0.parquet' is labelled already on line 2"),
                           ("file,mass_kg,com_x_m,com_y_m,com_z_m\nrun0.parquet,1,0,nan,0.05\n",
                            "must be finite numbers"),
                           ("file,mass_kg\nrun0.parquet,1.5\nrun1.parquet,1.5\n", "at least two different masses")):
        (folder / "labels.csv").write_text(labels)
        code, _, err = call(*args)
        assert code == 2 and needle in err, (labels, err)
    code, _, err = call("predict", "--model", str(folder / "labels.csv"), str(test))
    assert code == 2 and "checkpoint" in err


def test_train_config_is_what_the_estimator_and_cli_default_to():
    import inspect

    from payloadid.cli import train

    est = inspect.signature(NeuralEstimator.__init__).parameters
    cli = inspect.signature(train).parameters
    for k, v in TrainConfig().to_dict().items():
        if k in est and k != "model":
            assert est[k].default == v, k
        if k in cli:
            assert cli[k].default.default == v, k


def test_a_network_without_a_size_is_built_at_its_models_own():
    from payloadid.neural.config import MODEL_SIZES, SIZE, model_size

    phys = ESTIMATORS["physics_fno"]()
    assert phys.size() == MODEL_SIZES["physics_fno"] and ESTIMATORS["fno"]().size() == SIZE
    assert ESTIMATORS["physics_fno"](width=24).size() == {**MODEL_SIZES["physics_fno"], "width": 24}
    # the FNO's pooling follows the modes the network is built with
    extra = phys._model_extra(Normaliser(0.0, 1.0))
    assert extra["pool"] == TrainConfig().window // (4 * MODEL_SIZES["physics_fno"]["modes"])
    assert model_size("fno", modes=8) == {**SIZE, "modes": 8}
    with pytest.raises(PayloadIDError, match="width must be at least 1"):
        TrainConfig(width=0)


def test_variable_k_picks_per_load_range_the_k_its_held_out_runs_favour(runs, tmp_path):
    """Seed 2's variable K: one network per K, the load range cut at the training masses'
    quantiles, per part the K with the smallest held-out error, routed by a coarse estimate."""
    recs, masses = runs
    masses = np.asarray(masses)
    est = ESTIMATORS["fno_ffnn_vk"](**{**FAST, "modes": 6}, ks=(2, 4), ranges=2).fit(recs, masses)
    assert sorted(est.members_) == [2, 4, 6] and [m.modes for m in est.members_.values()] == [2, 4, 6]
    assert est.edges_.tolist() == [float(np.quantile(masses, 0.5))]
    _, va = est._split(masses, est.ranges)  # at least one held-out load a range
    assert set(masses[va]).isdisjoint(np.delete(masses, va))  # whole loads held out
    assert all(row["validation_recordings"] > 0 for row in est.sweep_)  # each range scored on its own loads
    held = sorted({float(m) for m in masses[va]})
    assert all(m.summary_["validation_masses_kg"] == held for m in est.members_.values())  # trained on that split
    for row, k in zip(est.sweep_, est.best_k_):  # the sweep's choice, recomputed from the members
        here = [i for i in va if np.searchsorted(est.edges_, masses[i], side="right") == row["part"]]
        if here:
            errs = {kk: np.mean([abs(m.predict([recs[i]])[0]["mass_kg"] - masses[i]) for i in here])
                    for kk, m in est.members_.items()}
            assert k == min(errs, key=errs.get)
    run = labelled_run(1.7, seed=31)
    out = est.predict([run])[0]
    assert np.isnan(est.graph_latency(run))  # no one graph to time
    coarse = est.members_[6].predict([run])[0]["mass_kg"]
    k = est.best_k_[int(np.searchsorted(est.edges_, coarse, side="right"))]
    assert out["k"] == k and out["coarse_kg"] == pytest.approx(coarse)
    assert out["mass_kg"] == pytest.approx(est.members_[k].predict([run])[0]["mass_kg"])
    est.save(tmp_path / "vk.pt")
    back = NeuralEstimator.load(tmp_path / "vk.pt")
    assert type(back) is type(est) and back.predict([run])[0]["mass_kg"] == pytest.approx(out["mass_kg"], abs=1e-6)
    with pytest.raises(PayloadIDError, match="single-K network"):
        back.export_onnx(tmp_path / "vk.onnx")


@pytest.mark.slow
def test_cli_trains_and_predicts_with_variable_k(tmp_path, runs):
    folder = _labelled_folder(tmp_path, runs)
    ck = tmp_path / "vk.pt"
    args = ["train", "--robot", "ur5", "--data", str(folder), "--out", str(ck), "--model", "fno_ffnn_vk"]
    for k, v in FAST.items():
        if k not in ("predict_hop", "threads"):
            args += [f"--{k}", str(v)]
    code, out, err = call(*args)
    assert code == 0, err
    assert "variable K from the held-out runs (coarse K 6)" in " ".join(out.split())
    test = tmp_path / "test.parquet"
    labelled_run(1.2, seed=77).write_parquet(test)
    code, out, err = call("predict", "--model", str(ck), str(test), "--json")
    assert code == 0, err
    row = json.loads(out.strip().splitlines()[-1])
    assert row["model"] == "fno_ffnn_vk" and row["k"] in (4, 6, 8, 12, 16, 20, 24)
    code, _, err = call("export", "--model", str(ck), "--onnx", str(tmp_path / "vk.onnx"))
    assert code == 2 and "single-K network" in err and len(err.strip().splitlines()) == 1


def test_std_scale_is_an_upper_confidence_bound_on_the_rms():
    """Over many draws of four standard-normal errors, the scale is at least the true std
    (1) in 90 % of them; the plain RMS is in about 41 %."""
    from payloadid.neural.estimator import STD_CONFIDENCE, std_scale

    z = np.random.default_rng(0).standard_normal((20000, 4))
    scales = np.array([std_scale(row) for row in z])
    assert np.mean(scales >= 1.0) == pytest.approx(STD_CONFIDENCE, abs=0.01)
    assert np.mean(np.sqrt(np.mean(z**2, 1)) >= 1.0) == pytest.approx(0.41, abs=0.02)
    # errors 1e-5 of the network's own std (an untrained variance head): the scale follows them down
    assert std_scale(1e-5 * z[0]) == pytest.approx(1e-5 * std_scale(z[0]), rel=1e-9)


def test_std_scale_counts_a_load_once_when_its_runs_share_the_error():
    """Two held-out loads of two runs each, every run of a load with the same error (as a
    network's error follows the load): counted by load the bound holds in 90 % of draws;
    counted by recording it would hold in only about 77 %."""
    from payloadid.neural.estimator import STD_CONFIDENCE, std_scale

    e = np.random.default_rng(1).standard_normal((20000, 2))
    z = np.repeat(e, 2, axis=1)  # (draws, 4): loads a, a, b, b
    groups = [1.0, 1.0, 3.0, 3.0]
    by_load = np.array([std_scale(row, groups) for row in z])
    by_run = np.array([std_scale(row) for row in z])
    assert np.mean(by_load >= 1.0) == pytest.approx(STD_CONFIDENCE, abs=0.01)
    assert np.mean(by_run >= 1.0) == pytest.approx(0.77, abs=0.02)


def test_a_network_that_learned_nothing_states_an_std_that_covers_its_own_loads(runs):
    """A network left at its start (lr 1e-12) reads about one mass for every run. Its held-out
    load is the middle one (1 kg), which that constant fits: calibrated on it alone the std
    missed four of the five training loads by 2.2-4.9 std. The example runs' own errors are a
    floor under the scale, so each of the five is inside 2 std."""
    from payloadid.neural.estimator import example_scale

    recs, masses = runs
    est = ESTIMATORS["ffnn"](**dict(FAST, lr=1e-12, epochs=1)).fit(recs, masses)
    assert est.summary_["validation_masses_kg"] == [1.0]
    rows = est.predict(recs[:5])
    z = np.array([(r["mass_kg"] - m) / r["mass_std_kg"] for r, m in zip(rows, masses[:5])])
    assert np.ptp([r["mass_kg"] for r in rows]) < 0.1  # it did not learn the mass
    assert np.all(np.abs(z) <= 2.0), z
    assert all(sum(w.startswith("the mass is uncertain") for w in r["warnings"]) == 1 for r in rows)  # as TS says
    assert example_scale(np.array([1.0, 1.0, 3.0]), np.array([0.0, 0.0, 1.0])) == pytest.approx(np.sqrt(5.0))


def stronger_drive(rec, k):
    """The run as a drive with k x its torque per ampere logs it: every current, measured
    and commanded, divided by k (built here, not by the code under test)."""
    currents = ("current", "control_current", "current_target")
    return Recording(rec.t, {s: v / k if s in currents else v for s, v in rec.signals.items()}, dict(rec.meta), [])


def ur5_calibration(scales, per_joint=None):
    """A calibration of the UR5 with these gain scales, the rest of its fields plain."""
    from payloadid.identification.calibration import Calibration

    n = len(scales)
    per_joint = [True] * n if per_joint is None else [bool(x) for x in per_joint]
    return Calibration(robot="ur5", scales=[float(x) for x in scales], scale_std=[0.01] * n, per_joint=per_joint,
                       common_scale=1.0, common_scale_std=0.01, reference_mass=2.0,
                       nominal_torque_per_amp=list(get_robot("ur5").torque_per_amp()))


def training_scales(net) -> np.ndarray:
    """A trained model's drive scales, NaN where training left a joint's undetermined."""
    return np.array([np.nan if x is None else x for x in net.summary_["drive_scales"]], float)


def test_variable_k_reads_another_drive_through_a_calibration_in_every_network(twin_runs):
    """Variable K's networks (the coarse one that routes, and the one routed to) all read the
    currents through the calibration: with it, another drive gives the runs' own prediction."""
    recs, masses = twin_runs
    settings = {**FAST, "epochs": 2, "modes": 6}
    vk = ESTIMATORS["fno_ffnn_vk"](robot="ur5", **settings, ks=(4,), ranges=2).fit(recs, masses)
    found = training_scales(vk)
    k = np.where(np.isfinite(found), [1.0, 1.1, 0.9, 1.0, 1.0, 1.0], 1.0)
    other = [stronger_drive(r, k) for r in recs[3:]]
    plain = vk.predict(recs[3:])
    raw = [o["mass_kg"] for o in vk.predict(other)]
    cal = ur5_calibration(np.where(np.isfinite(found), found * k, 1.0), np.isfinite(found))
    got = vk.use_calibration(cal).predict(other, unloaded_is_training=False)
    np.testing.assert_allclose([o["mass_kg"] for o in got], [o["mass_kg"] for o in plain], atol=1e-5)
    assert [o["k"] for o in got] == [o["k"] for o in plain]  # routed as the runs themselves
    # the other drive moves it, by more than 10x the tolerance above
    assert np.max(np.abs(np.array(raw) - [o["mass_kg"] for o in plain])) > 1e-4
    vk.use_calibration(None)
    assert all(m.current_scale_ is None for m in vk.members_.values())


def test_a_joint_either_calibration_leaves_undetermined_keeps_its_currents(twin_runs):
    recs, masses = twin_runs
    net = ESTIMATORS["ffnn"](**FAST).fit(recs, masses)
    net.summary_["drive_scales"] = [1.0, 2.0, 1.0, 1.0, 1.0, None]  # as if training did not fix joint 6
    cal = ur5_calibration([1.1, 1.2, 1.3, 1.4, 1.5, 1.6], per_joint=[True, True, False, True, True, True])
    net.use_calibration(cal)
    np.testing.assert_allclose(net.current_scale_, [1.1, 0.6, 1.0, 1.4, 1.5, 1.0])
    # the ratio's relative std: the calibration's (0.01 a joint) and the training scale's, in quadrature
    net.summary_["drive_scale_std"] = [0.02, 0.04, 0.01, 0.0, 0.01, None]
    net.use_calibration(cal)
    rel = np.hypot(0.01 / np.array([1.1, 1.2, 1.3, 1.4, 1.5, 1.6]), [0.02, 0.02, 0.01, 0.0, 0.01, 0.0])
    np.testing.assert_allclose(net.current_scale_std_, np.where([1, 1, 0, 1, 1, 0], rel, 0.0))
    # the same errors as independent terms, which the drive part adds through the network's slopes
    diag = sum(v * f**2 for f, v in net.current_scale_terms_)
    np.testing.assert_allclose(np.sqrt(diag), net.current_scale_std_, atol=1e-12)
    del net.summary_["drive_scale_std"]  # a checkpoint from before it was kept: the calibration's alone
    net.use_calibration(cal)
    np.testing.assert_allclose(net.current_scale_std_, np.where([1, 1, 0, 1, 1, 0], 0.01 / np.array(cal.scales), 0.0))
    net.use_calibration(None)


def test_a_calibration_reads_another_drive_on_the_training_scale(twin_runs, tmp_path):
    """Training finds its runs' own torque-per-ampere scales; a calibration of a drive whose
    currents are those runs' divided by k (k x the torque per ampere) then gives the same
    prediction as the runs themselves, and without it the prediction moves."""

    recs, masses = twin_runs
    net = ESTIMATORS["ffnn"](**FAST).fit(recs, masses)
    found = training_scales(net)
    true = np.array(recs[0].meta["true_torque_per_amp"]) / get_robot("ur5").torque_per_amp()
    # the main axes carry the payload's torque; one 8 s pair with 2 kg fixes them to a few %
    assert np.abs(found[:3] / true[:3] - 1).max() < 0.05
    # another drive, k x the torque per ampere where training determined its own scale
    k = np.where(np.isfinite(found), [1.1, 0.9, 1.05, 0.95, 1.2, 0.85], 1.0)
    other = [stronger_drive(r, k) for r in recs[3:]]
    plain = [o["mass_kg"] for o in net.predict(recs[3:])]
    raw = [o["mass_kg"] for o in net.predict(other)]
    cal = ur5_calibration(np.where(np.isfinite(found), found * k, 1.0), np.isfinite(found))
    got = [o["mass_kg"] for o in net.use_calibration(cal).predict(other)]
    np.testing.assert_allclose(got, plain, atol=1e-5)
    assert np.max(np.abs(np.array(raw) - plain)) > 1e-3
    assert [o["mass_kg"] for o in net.use_calibration(None).predict(other)] == pytest.approx(raw, abs=1e-9)
    # the command line: a checkpoint keeps the scales, predict --calibration takes a file
    ck, cf, run = tmp_path / "m.pt", tmp_path / "cal.json", tmp_path / "run.parquet"
    net.save(ck)
    cal.write(cf)
    other[1].write_parquet(run)
    code, out, err = call("predict", "--model", str(ck), "--calibration", str(cf), str(run), "--json")
    assert code == 0, err
    assert json.loads(out.strip().splitlines()[-1])["mass_kg"] == pytest.approx(plain[1], abs=1e-5)
    cal.robot = "ur10e"
    with pytest.raises(PayloadIDError, match="made for robot 'ur10e'"):
        net.use_calibration(cal)


def test_a_run_of_known_mass_calibrates_the_network_itself(twin_runs, tmp_path):
    """read_known: a run of known mass from another drive (every joint's torque per ampere
    1.08 x the training one's, so its currents read 8 % low), read as the runs are; every
    later mass is multiplied by the known mass over that reading. The known run then reads as
    its mass, another run of that drive about as the training drive's own run does, and the
    std carries the known reading's own part. A calibration clears it; the command line takes
    --known with --known-mass, and refuses either alone."""
    recs, masses = twin_runs
    net = ESTIMATORS["physics_fno"](robot="ur5", **{**FAST, "epochs": 3, "window": 512, "hop": 64,
                                                     "predict_hop": 64}).fit(recs, masses)
    k = np.full(6, 1.08)
    known, run, unloaded = stronger_drive(recs[5], k), stronger_drive(recs[4], k), stronger_drive(recs[3], k)
    own = net.predict([recs[4]], unloaded=recs[3])[0]["mass_kg"]  # the training drive, another of its runs
    raw = net.predict([run], unloaded=unloaded)[0]
    assert abs(raw["mass_kg"] - own) > 0.05  # the other drive reads several % off
    net.read_known(known, 2.0, unloaded=unloaded)
    assert net.known_["gain"] == pytest.approx(2.0 / net.known_["reading_kg"])
    assert net.predict([known], unloaded=unloaded)[0]["mass_kg"] == pytest.approx(2.0, abs=1e-9)
    got = net.predict([run], unloaded=unloaded)[0]
    assert got["mass_kg"] == pytest.approx(raw["mass_kg"] * net.known_["gain"], rel=1e-12)
    assert abs(got["mass_kg"] - own) < 0.25 * abs(raw["mass_kg"] - own)
    parts = got["mass_std_parts_kg"]
    assert parts["known_run"] == pytest.approx(got["mass_kg"] * net.known_["relative_std"])
    assert got["mass_std_kg"] == pytest.approx(np.sqrt(sum(v * v for v in parts.values())))
    with pytest.raises(PayloadIDError, match="not near its known 20 kg"):
        net.read_known(known, 20.0, unloaded=unloaded)
    assert net.known_ is None  # a refused reading leaves no gain
    net.read_known(known, 2.0, unloaded=unloaded).use_calibration(None)
    assert net.known_ is None and net.predict([run], unloaded=unloaded)[0]["mass_kg"] == pytest.approx(raw["mass_kg"])
    ck, files = tmp_path / "m.pt", [tmp_path / f"{n}.parquet" for n in ("known", "run", "unloaded")]
    net.save(ck)
    for f, r in zip(files, (known, run, unloaded)):
        r.write_parquet(f)
    code, out, err = call("predict", "--model", str(ck), "--reference", str(files[2]), "--known", str(files[0]),
                          "--known-mass", "2", str(files[1]), "--json")
    assert code == 0, err
    row = json.loads(out.strip().splitlines()[-1])
    assert row["mass_kg"] == pytest.approx(got["mass_kg"], abs=1e-5) and "known_run" in row["mass_std_parts_kg"]
    for extra, words in ((["--known", str(files[0])], "go together"), (["--known-mass", "2"], "go together"),
                         (["--known", str(files[0]), "--known-mass", "-1"], "--known-mass must be above 0")):
        code, _, err = call("predict", "--model", str(ck), *extra, str(files[1]))
        assert code == 2 and words in err and "Traceback" not in err, err


def test_a_known_run_read_against_the_same_unloaded_run_takes_out_the_drive_error_they_share(twin_runs):
    """A drive error moves the known reading as it moves every other reading against the same
    unloaded run (one arm's currents, scaled alike), so read_known's gain takes out their
    common part: the drive part of the std is then what is left, this reading's slope less
    the known reading's times mass / reading. Checked to first order against the whole
    pipeline (read_known and predict) run again on the same arm with joint 2's currents 5 %
    stronger in every run. Against another unloaded run the drive part is the reading's own,
    times the gain."""
    recs, masses = twin_runs
    net = ESTIMATORS["physics_fno"](robot="ur5", **{**FAST, "epochs": 3, "window": 512, "hop": 64,
                                                     "predict_hop": 64}).fit(recs, masses)
    k = np.full(6, 1.08)
    known, run, unloaded = (stronger_drive(r, k) for r in (recs[5], recs[4], recs[3]))
    raw = net.predict([run], unloaded=unloaded)[0]
    net.read_known(known, 2.0, unloaded=unloaded)
    reading, slope_known, g = net.known_["reading_kg"], np.asarray(net.known_["drive_slope"]), net.known_["gain"]
    got = net.predict([run], unloaded=unloaded)[0]
    assert "known run" in got["drive"]["method"]
    assert got["mass_std_parts_kg"]["drive"] < 0.5 * g * raw["mass_std_parts_kg"]["drive"]
    left = np.asarray(raw["drive"]["slope_kg"]) - raw["mass_kg"] / reading * slope_known
    j, step = 1, 0.05
    k2 = k / np.where(np.arange(6) == j, 1 + step, 1.0)  # joint 2's currents 5 % stronger
    known2, run2, unloaded2 = (stronger_drive(r, k2) for r in (recs[5], recs[4], recs[3]))
    net.read_known(known2, 2.0, unloaded=unloaded2)
    moved = net.predict([run2], unloaded=unloaded2)[0]["mass_kg"] - got["mass_kg"]
    assert moved == pytest.approx(g * step * left[j], rel=0.2, abs=1e-6)
    net.read_known(known, 2.0, unloaded=unloaded)
    other = net.predict([run], unloaded=recs[3])[0]  # the training drive's unloaded run, not the known run's
    alone = net.use_calibration(None).predict([run], unloaded=recs[3])[0]
    assert "known run" not in other["drive"]["method"]
    assert other["mass_std_parts_kg"]["drive"] == pytest.approx(g * alone["mass_std_parts_kg"]["drive"], rel=1e-9)


@pytest.mark.parametrize("name", ["physics_fno", "pinn"])
def test_the_unloaded_runs_noise_part_is_the_spread_of_readings_over_its_noise(twin_runs, name):
    """physics_fno and the PINN read the torque difference against the unloaded run they are
    given, so every reading against that run shares the run's noise. The std's unloaded_run
    part says how far that noise moves the mass: with white noise (drawn here) on both runs'
    currents, it is about the spread of one loaded run's readings over draws of the unloaded
    run's noise."""
    recs, masses = twin_runs
    net = ESTIMATORS[name](robot="ur5", **{**FAST, "epochs": 3, "window": 512, "hop": 64,
                                           "predict_hop": 64}).fit(recs, masses)
    rng = np.random.default_rng(3)

    def noisy(rec, std):
        sig = dict(rec.signals)
        sig["current"] = sig["current"] + std * rng.standard_normal(sig["current"].shape)
        return Recording(rec.t, sig, dict(rec.meta), [])

    loaded = noisy(recs[4], 0.1)
    reads = [net.predict([loaded], unloaded=noisy(recs[3], 0.1))[0] for _ in range(16)]
    spread = np.std([r["mass_kg"] for r in reads], ddof=1)
    stated = np.mean([r["mass_std_parts_kg"]["unloaded_run"] for r in reads])
    assert 0.5 < stated / spread < 2.0, (stated, spread)
    # the twin's own noise (0.02 A) moves it less
    quiet = net.predict([recs[4]], unloaded=recs[3])[0]["mass_std_parts_kg"]["unloaded_run"]
    assert quiet < 0.5 * stated


@pytest.mark.parametrize("name", ["physics_fno", "ffnn"])
def test_an_unloaded_run_of_another_drive_widens_the_std(twin_runs, name, tmp_path):
    """A network given an unloaded run that is not the training set's: along the training
    trajectory, the unloaded currents' ratio to the training run's says how far the drive may
    be from the training one, and the std carries it through the network. The same drive
    (another run of the twin) adds little on the main axes; a drive with 1.1 and 0.93 x the
    torque per ampere on joints 2 and 3 is found to about 1 % and widens the std, with a
    warning; its calibration takes the currents back and the ratio with them. A checkpoint
    keeps the training run it compares with."""
    recs, masses = twin_runs
    # physics_fno on windows long enough for its in-window least squares to determine the
    # mass: on FAST's 64 samples some windows' least squares is so ill-conditioned that the
    # prediction moves by 0.15 kg for a change of its input in the 7th digit, and a 1 % scale
    # of a current reads that, not the drive
    long = {"window": 512, "hop": 64, "predict_hop": 64} if name == "physics_fno" else {}
    net = ESTIMATORS[name](robot="ur5", **{**FAST, "epochs": 3, **long}).fit(recs, masses)
    run = recs[4]  # 1 kg
    assert "drive" not in net.predict([run])[0]  # the training set's own unloaded run: its drive
    same = net.predict([run], unloaded=recs[3])[0]
    assert same["drive"]["method"] == "unloaded-current ratio"
    assert np.abs(same["drive"]["scale_error"][1:3]).max() < 0.01
    k = np.array([1.0, 1.1, 0.93, 1.0, 1.0, 1.0])
    other = net.predict([stronger_drive(run, k)], unloaded=stronger_drive(recs[3], k))[0]
    err = np.array(other["drive"]["scale_error"])
    assert abs(err[1] - 0.1) < 0.01 and abs(err[2] + 0.07) < 0.01
    parts = other["mass_std_parts_kg"]
    assert other["mass_std_kg"] == pytest.approx(np.sqrt(sum(v * v for v in parts.values())))
    # a model that reads the torque difference carries the unloaded run's noise too
    assert ("unloaded_run" in parts) == (name == "physics_fno")
    # the joints of the drive error carry it: their parts of the mass grow with it (the same
    # drive's wrist ratios, friction, stay as they were; a network three epochs in on short
    # windows can be very sensitive there, so the total is not compared)
    mine, base = np.abs(other["drive"]["mass_parts_kg"][1:3]), np.abs(same["drive"]["mass_parts_kg"][1:3])
    assert np.all(mine > 5 * base)
    # warned where the drive moves the mass by 1 %: physics_fno's least squares follows the
    # currents; a raw network three epochs in hardly reads them
    warned = any("another drive" in w for w in other["warnings"])
    assert warned == (parts["drive"] > 0.01 * other["mass_kg"])
    assert warned or name != "physics_fno"
    assert all("joint 2" in w for w in other["warnings"] if "another drive" in w)  # the largest ratio's joint
    if warned:  # trained on a twin that ran with a calibration's drive (sim2real): no advice to calibrate
        net.summary_["twin_drive"] = "calibration"
        twin = net.predict([stronger_drive(run, k)], unloaded=stronger_drive(recs[3], k))[0]
        del net.summary_["twin_drive"]
        said = [w for w in twin["warnings"] if "differ from the twin's" in w]
        assert len(said) == 1 and "joint 2" in said[0] and "--calibration" not in said[0]
        assert twin["mass_kg"] == other["mass_kg"] and twin["mass_std_kg"] == other["mass_std_kg"]
    found = training_scales(net)
    assert np.all(np.isfinite(found[1:3]))
    cal = ur5_calibration(np.where(np.isfinite(found), found * k, 1.0), np.isfinite(found))
    back = net.use_calibration(cal).predict([stronger_drive(run, k)], unloaded=stronger_drive(recs[3], k))[0]
    net.use_calibration(None)
    # through the calibration the drive reads as the training one again, with the error of the
    # ratio of the two scales added in quadrature, as TS's std carries its calibration's: the
    # calibration's own (0.01 a joint here) and the training runs' scale's, each relative. Along
    # the training trajectory the ratio stays: through the calibration it reads what else the arm
    # does otherwise (friction, noise), which the network reads as it reads a drive
    t_std = np.array([np.nan if x is None else x for x in net.summary_["drive_scale_std"]], float)
    assert np.all(t_std[1:3] > 0)
    ratio_std = np.hypot(0.01 / (found * k), t_std / found)[1:3]
    np.testing.assert_allclose(np.abs(back["drive"]["scale_error"][1:3]),
                               np.hypot(same["drive"]["scale_error"][1:3], ratio_std), atol=1e-6)
    assert back["drive"]["method"] == "unloaded-current ratio and the calibration"
    net.save(tmp_path / "m.pt")
    again = NeuralEstimator.load(tmp_path / "m.pt").predict([run], unloaded=recs[3])[0]
    np.testing.assert_allclose(again["drive"]["mass_parts_kg"], same["drive"]["mass_parts_kg"], atol=1e-6)


def test_on_another_robot_the_drive_is_the_catalogs_or_the_calibrations(twin_runs):
    """physics_fno trained on the UR5 reads a UR10e run (use_robot) through its least squares
    alone, without the correction it learned on the UR5. The training run's motion is
    not this robot's, so without a calibration the drive's error is the catalog's 10 % a joint,
    said in a warning; with a calibration of the UR10e, every joint reads the calibration's
    estimate, one it left open too, and carries its error instead."""
    from payloadid.identification.calibration import Calibration, drive_prior

    recs, masses = twin_runs
    net = ESTIMATORS["physics_fno"](robot="ur5", **{**FAST, "epochs": 3, "window": 512, "hop": 64,
                                                     "predict_hop": 64}).fit(recs, masses)
    spec = get_robot("ur10e")
    traj = design_excitation(Dynamics(spec), ExcitationConfig(maxiter=5, duration=8.0)).trajectory
    twin = Twin(spec, TwinConfig(), seed=6)
    unloaded, run = twin.run(traj, None, run=0), twin.run(traj, payload_link(3.0, (0.0, 0.0, 0.05)), run=1)
    # on another robot the least squares alone: a correction forced on (the head's bias) moves the
    # training robot's reading and not the other robot's, where it equals a copy without one
    import copy

    with torch.no_grad():
        net.net_.head.net[-1].bias[0] += 0.5
    plain = copy.deepcopy(net)
    with torch.no_grad():
        plain.net_.head.net[-1].weight[0].zero_()
        plain.net_.head.net[-1].bias[0].zero_()
    here = [e.predict([recs[4]], unloaded=recs[3])[0]["mass_kg"] for e in (net, plain)]
    assert abs(here[0] - here[1]) > 0.01
    net.use_robot("ur10e")
    plain.use_robot("ur10e")
    raw = net.predict([run], unloaded=unloaded)[0]
    assert raw["mass_kg"] == pytest.approx(plain.predict([run], unloaded=unloaded)[0]["mass_kg"], abs=1e-9)
    assert any("least squares alone" in w for w in raw["warnings"])
    assert raw["drive"]["method"] == "catalog prior"
    assert raw["drive"]["scale_error"] == pytest.approx([drive_prior(spec)] * 6)
    assert any("not of the training trajectory" in w for w in raw["warnings"])
    assert any("trained on ur5 and reads ur10e" in w for w in raw["warnings"])
    found = training_scales(net)
    assert np.isfinite(found[3]) and not np.isfinite(found[5])
    per_joint = [True, True, True, False, True, False]  # joints 4 and 6 left open by the calibration
    scales = np.array([1.0, 0.98, 1.02, 0.95, 1.0, 1.1])
    cal = Calibration(robot="ur10e", scales=list(scales), scale_std=[0.003] * 6, per_joint=per_joint,
                      common_scale=1.0, common_scale_std=0.01, reference_mass=3.0,
                      nominal_torque_per_amp=list(spec.torque_per_amp()))
    got = net.use_calibration(cal).predict([run], unloaded=unloaded)[0]
    # the UR5's joints are not the UR10e's: every joint, an open one too, reads the calibration's
    # estimate over the training drive's common scale (its line carries that one), not over its
    # own joint's training scale; the error of each is the calibration's
    common = np.exp(np.mean(np.log(found[np.isfinite(found)])))
    np.testing.assert_allclose(net.current_scale_, scales / common, rtol=1e-9)
    err = np.array(got["drive"]["scale_error"])
    np.testing.assert_allclose(err, 0.003 / scales, rtol=1e-9)
    assert got["drive"]["method"] == "calibration"
    # its errors as they come together: each measured joint's own, the common scale's shared by the open ones
    slope = np.array(got["drive"]["slope_kg"])
    want = np.sqrt(sum(v * float(slope @ f) ** 2 for f, v in cal.scale_terms()))
    assert got["drive"]["mass_std_kg"] == pytest.approx(want, rel=1e-9)
    assert got["drive"]["mass_std_kg"] < 0.5 * raw["drive"]["mass_std_kg"]
    assert not any("not of the training trajectory" in w for w in got["warnings"])
    net.use_calibration(None)
    net.use_robot("ur5")
    back = net.predict([recs[4]], unloaded=recs[3])[0]
    assert back["mass_kg"] == pytest.approx(here[0], abs=1e-9)  # the correction back on
    assert not any("reads" in w for w in back["warnings"])


@pytest.mark.parametrize("name", ["physics_fno", "ffnn"])
def test_a_runs_windows_scale_with_its_currents_as_the_windows_of_a_scaled_run(twin_runs, name):
    """The drive part scales a run's windows instead of preparing the run again for each
    joint: the same as the windows of a run whose currents are scaled (both runs' for
    physics_fno, which reads their difference, less the arm's own torque change between the
    two motions, which no drive scales), and one pass for all joints gives what each joint's
    own pass gives."""
    from payloadid.neural.estimator import with_current_scale

    recs, masses = twin_runs
    net = ESTIMATORS[name](robot="ur5", **{**FAST, "epochs": 1}).fit(recs, masses)
    run, u = recs[4], recs[3]
    k = np.array([1.0, 1.1, 0.93, 1.0, 1.2, 1.0])
    base, measured = net._run_windows_and_currents(run, u)
    assert np.array_equal(base, net._run_windows(run, u))
    fast = net._scaled_windows(base, k, measured)
    slow = net._run_windows(with_current_scale(run, k), with_current_scale(u, k) if name == "physics_fno" else u)
    assert np.abs(fast - base).max() > 1e-3  # the scale reaches the windows
    np.testing.assert_allclose(fast, slow, rtol=1e-5, atol=1e-5 * np.abs(slow).max())
    many = net._predict_many([base, fast])
    assert many == [pytest.approx(net._predict_windows(base), rel=1e-5),
                    pytest.approx(net._predict_windows(fast), rel=1e-5)]


def test_physics_fno_reads_a_run_of_another_log_rate_on_its_training_clock(twin_runs):
    """A pair logged at 100 Hz (interpolated here from the 125 Hz twin runs, not by the code
    under test) is put on the training clock: the same windows, each as long in time as in
    training, and a prediction near the one of the original runs."""
    from payloadid.recording.record import Recording

    recs, masses = twin_runs
    net = ESTIMATORS["physics_fno"](robot="ur5", **{**FAST, "epochs": 3}).fit(recs, masses)

    def at(rec, rate):
        t = np.arange(rec.t[0], rec.t[-1], 1 / rate)
        return Recording(t, {k: np.column_stack([np.interp(t, rec.t, v[:, j]) for j in range(v.shape[1])])
                             for k, v in rec.signals.items()}, dict(rec.meta), [])

    plain = net.predict([recs[5]], unloaded=recs[3])[0]
    slow = net.predict([at(recs[5], 100.0)], unloaded=at(recs[3], 100.0))[0]
    assert slow["windows"] == plain["windows"]
    assert abs(slow["mass_kg"] - plain["mass_kg"]) < 0.05 * plain["mass_kg"]


def test_the_held_out_score_of_a_network_that_starts_as_an_estimate_is_the_runs_error():
    """Early stopping scores each held-out run of physics_fno (its start is its least squares)
    by the mean of its windows, as predict reads a run: windows that scatter around the right
    mass score zero, windows that all agree on a wrong one score its square. A network from
    random weights is scored on its windows one by one."""

    class Windows(torch.nn.Module):  # its output is its input: (batch, 1) -> (batch, 2)
        def forward(self, x):
            return torch.cat([x, torch.zeros_like(x)], dim=1)

    class Estimate(Windows):
        start_is_an_estimate = True

    assert build_model("physics_fno", channels=72, length=64, modes=4).start_is_an_estimate
    est, ynorm = NeuralEstimator(), Normaliser(np.float32(1.0), np.float32(2.0))
    scatter = torch.tensor([[-1.0], [1.0], [-1.0], [1.0]])  # normalised: the mean 0 is the 1 kg run's truth
    steady = torch.full((4, 1), 0.1)
    moved = [0.0, 0.0]  # what a run's own readout adds (_run_moved: nothing here)
    assert est._val_errors(Estimate(), [(scatter,), (steady,)], [1.0, 1.0], ynorm, moved) == pytest.approx([0.0, 0.01])
    assert est._val_errors(Windows(), [(scatter,), (steady,)], [1.0, 1.0], ynorm, moved) == pytest.approx([1.0, 0.01])


def test_an_epoch_replaces_a_start_that_is_an_estimate_only_when_clearly_better():
    """By more than twice the standard error of the paired difference of the held-out runs'
    losses: a lower mean alone is not enough."""
    start = np.array([1.0, 2.0, 1.5, 1.2])
    assert clearly_better(start - 0.5, start)  # every run better by the same: no spread
    assert not clearly_better(start * np.array([0.2, 1.6, 0.5, 1.1]), start)  # lower on average, by chance
    assert not clearly_better(start + 0.1, start)
    assert clearly_better(np.array([0.5]), np.array([1.0])) and not clearly_better(np.array([1.5]), np.array([1.0]))


def test_training_keeps_the_untrained_network_when_no_epoch_beats_it_on_the_held_out_loads(twin_runs):
    """Early stopping counts the start as a candidate: physics_fno starts as its least
    squares, and training that only makes it worse on the held-out loads (here a learning
    rate far too large) leaves the least squares as the model."""
    recs, masses = twin_runs
    est = ESTIMATORS["physics_fno"](robot="ur5", **{**FAST, "epochs": 3, "lr": 10.0}).fit(recs, masses)
    assert est.summary_["best_epoch"] == 0 and est.summary_["epochs_run"] == 3
    from payloadid.cli import _best_epoch

    assert _best_epoch(est.summary_) == (" before any epoch (the untrained least squares; no epoch beat it clearly "
                                         "on the held-out runs)")  # what train prints
    assert all(h["val_mse"] > est.summary_["best_val_mse"] for h in est.history_)
    run = recs[4]  # a 1 kg run
    net = est.net_
    with torch.no_grad():  # the run's least squares over all the windows predict reads
        ls = net.run_least_squares(torch.from_numpy(est._run_windows(run)))[0]
    start = net.ls_offset.item() + net.ls_scale.item() * ls  # through the start's line (start_line)
    a, b = est.output_fit_  # the output's line on its example runs, on top of what the network kept
    assert est.predict([run])[0]["mass_kg"] == pytest.approx(a + b * start, abs=1e-5)
    assert abs(start - 1.0) < 0.25  # windows of 64 samples (0.5 s) are excited poorly: a rough mass


def test_a_network_kept_at_its_start_states_the_std_of_every_run_read_through_the_line_of_the_others(twin_runs):
    """Kept at its untrained start, physics_fno is a fixed reading of each run through a line
    fitted on the runs: its std is calibrated on every example run read through the line
    fitted on the others (each load once), not on the held-out loads alone, and is at least
    the RMS of those out-of-sample errors, load by load; a network whose trained epoch won
    keeps the held-out recordings' calibration."""
    from payloadid.neural.estimator import line_loo_errors

    recs, masses = twin_runs
    est = ESTIMATORS["physics_fno"](robot="ur5", **{**FAST, "epochs": 3, "lr": 10.0}).fit(recs, masses)
    assert est.summary_["best_epoch"] == 0
    assert est.summary_["std_calibrated_on"] == "every example run through the line of the others"
    runs = [r for k, r in enumerate(recs) if k]  # the first run is the unloaded one the others are read against
    m = np.array(masses[1:], float)
    rows = est.predict(runs)
    pred, std = np.array([r["mass_kg"] for r in rows]), np.array([r["mass_std_kg"] for r in rows])
    z = line_loo_errors(pred, m) / std
    assert all(np.sqrt(np.mean(z[m == load] ** 2)) <= 1.0 + 1e-9 for load in np.unique(m))
    fno = ESTIMATORS["fno"](**FAST).fit(recs, masses)  # no start that is an estimate
    assert fno.summary_["std_calibrated_on"] == "the held-out recordings"


def test_physics_fno_starts_from_the_line_of_its_training_masses_on_its_least_squares():
    """A drive 8 % weaker than the catalog on every joint: the least squares read every mass
    8 % low, and the network starts from their line on the training runs (ls_offset +
    ls_scale x each run's least squares), so its start, what every epoch must beat, reads the
    training masses; and the same runs at the catalog's torque per ampere start near the
    identity."""
    from payloadid.neural.estimator import with_current_scale

    from tests.conftest import make_twin_runs

    recs, masses = make_twin_runs([0.0, 0.5, 1.0, 1.5, 2.0, 0.0])  # a line needs three loads (output_fit)
    weak = [with_current_scale(r, np.full(6, 0.92)) for r in recs]
    settings = dict(robot="ur5", **{**FAST, "epochs": 1, "lr": 1e-12})  # the start, as trained
    scales = {}
    for label, runs in (("catalog", recs), ("weak", weak)):
        est = ESTIMATORS["physics_fno"](**settings).fit(runs, masses)
        net = est.net_
        scales[label] = net.ls_scale.item()
        with torch.no_grad():
            for run, m in zip(runs, masses):
                ls = net.run_least_squares(torch.from_numpy(est._run_windows(run)))[0]
                if m > 0:
                    assert abs(net.ls_offset.item() + scales[label] * ls - m) < 0.05 * m, (label, m)
                    if label == "weak":  # the least squares alone: 8 % low
                        assert ls < 0.95 * m
    assert abs(scales["catalog"] - 1.0) < 0.1
    assert scales["weak"] / scales["catalog"] == pytest.approx(1 / 0.92, rel=0.01)


def test_physics_channels_take_the_arms_own_torque_change_between_the_motions_out():
    """A loaded run that carries nothing but moves a little otherwise than the unloaded one
    (the loaded arm tracks differently) has no payload torque: physics_fno's torque
    difference loses the nominal arm's torque change between the two motions, as TS's
    tracking correction does; a checkpoint from before it (tracking=False) reads the raw
    difference."""
    from payloadid.neural.physics import physics_channels

    spec = get_robot("ur5")
    dyn = Dynamics(spec)
    gains = spec.torque_per_amp()
    t = np.arange(0, 8.0, 1 / 125)
    w = 2 * np.pi / np.array([4.0, 2.0, 8.0 / 3, 8.0, 4.0, 2.0])

    def run(dev):  # the path off by dev x a wave of its own (not a delay, which alignment takes out),
        # its currents the nominal arm's torque along it
        q = 0.6 * np.sin(np.outer(t, w)) + dev * np.sin(np.outer(t, 1.7 * w) + 0.5)
        qd = 0.6 * w * np.cos(np.outer(t, w)) + dev * 1.7 * w * np.cos(np.outer(t, 1.7 * w) + 0.5)
        qdd = -0.6 * w**2 * np.sin(np.outer(t, w)) - dev * (1.7 * w) ** 2 * np.sin(np.outer(t, 1.7 * w) + 0.5)
        return Recording(t, {"q": q, "qd": qd, "current": dyn.rnea(q, qd, qdd) / gains}, {"robot": "ur5"})

    u, lo = run(0.0), run(0.005)  # 5 mrad of tracking error
    n = spec.dof
    raw = physics_channels(dyn, gains, u, lo, tracking=False)[:, 10 * n:11 * n]
    corrected = physics_channels(dyn, gains, u, lo)[:, 10 * n:11 * n]
    inner = slice(len(raw) // 10, -len(raw) // 10)  # away from the filters' ends
    rms = lambda v: np.sqrt(np.mean(np.square(v[inner]), axis=0))  # noqa: E731
    assert np.all(rms(raw)[:3] > 0.02)  # N.m on the main axes: what the payload's columns would read
    assert np.all(rms(corrected) < 0.02 * rms(raw))


def test_physics_fno_keeps_its_tracking_correction_and_warns_against_its_training_statistics(twin_runs, tmp_path):
    """The checkpoint says whether its torque difference is tracking-corrected (one from before
    reads it raw, as it was trained), and the out-of-range warning compares a run's channels
    with the training windows' statistics in the channels' units (physics_fno does not
    normalise them: compared with a normaliser of (0, 1) every run heavier than a few
    hundred grams was called several std away)."""
    recs, masses = twin_runs
    est = ESTIMATORS["physics_fno"](robot="ur5", **{**FAST, "epochs": 1}).fit(recs, masses)
    assert est.tracking_ is True
    assert not [w for r in est.predict(recs) for w in r["warnings"] if "training std away" in w]
    n = est.dof_
    off = recs[2]  # the 2 kg run with a constant current offset on joint 2 of 6 training std of its torque difference
    cur = off.signals["current"].copy()
    cur[:, 1] += 6 * est.x_stats_.std[10 * n + 1] / est.gains_[1]
    off = Recording(off.t, {**off.signals, "current": cur}, dict(off.meta), [])
    assert any("signal dtau[2] is" in w for w in est.predict([off])[0]["warnings"])
    p = tmp_path / "m.pt"
    est.save(p)
    back = NeuralEstimator.load(p)
    assert back.tracking_ is True and back.predict([recs[4]])[0]["mass_kg"] == est.predict([recs[4]])[0]["mass_kg"]
    ck = est.checkpoint()
    del ck["tracking_correction"], ck["x_stats"]
    torch.save(ck, str(p))
    old = NeuralEstimator.load(p)
    assert old.tracking_ is False and old.x_stats_ is None
    assert not [w for w in old.predict([recs[2]])[0]["warnings"] if "training std away" in w]


def test_a_calibrations_braking_ratios_scale_the_braking_currents_against_the_training_runs(twin_runs):
    """A drive whose braking torque per ampere is b x the training runs' (its driving one the
    same), calibrated with braking ratios: where the current brakes, it is read by the ratio of
    the calibration's braking ratio to the training runs', so the drive reads as the training
    runs do; by the driving scales alone (a checkpoint from before) it does not."""
    from payloadid.identification import calibrate

    recs, masses = twin_runs
    net = ESTIMATORS["physics_fno"](robot="ur5", **FAST).fit(recs, masses)
    trained = np.array([np.nan if x is None else x for x in net.summary_["drive_braking_ratios"]], float)
    # the shoulder and elbow, which this calibration measures (the test asserts it): a joint whose
    # scale it leaves open keeps its currents, braking ones too
    b = np.where(np.isfinite(trained), [1.15, 1.1, 1.0, 1.0, 1.0, 1.0], 1.0)
    currents = ("current", "control_current", "current_target")

    def braking_stronger(rec):  # built here: where current x velocity < 0, b x the torque per ampere
        qd = rec.signals["qd"]
        sig = {s: np.where(v * qd < 0, v / b, v) if s in currents else v for s, v in rec.signals.items()}
        return Recording(rec.t, sig, dict(rec.meta), [])

    other = [braking_stronger(r) for r in recs]
    cal = calibrate(get_robot("ur5"), other[0], other[2], masses[2], braking=True, leave_one_out=False)
    ratio = np.array(cal.braking_ratio) / trained
    known = np.isfinite(ratio)
    assert known[:2].all()
    np.testing.assert_allclose(ratio[known], b[known], rtol=0.05)  # the calibration finds the braking drive's change
    plain = np.array([o["mass_kg"] for o in net.predict(recs[3:])])
    got = np.array([o["mass_kg"] for o in net.use_calibration(cal).predict(other[3:])])
    open_ = ~np.array(cal.per_joint, bool)
    assert not open_[:2].any()  # the shoulder and elbow: their scales measured, their braking read by the ratio
    np.testing.assert_array_equal(net.current_braking_scale_[open_], 1.0)  # a joint left open keeps its currents
    net.current_braking_scale_ = None  # as a checkpoint from before reads it
    old = np.array([o["mass_kg"] for o in net.predict(other[3:])])
    assert np.max(np.abs(got - plain)) < 0.005  # 1.6 g at most
    assert np.max(np.abs(old - plain)) > 10 * np.max(np.abs(got - plain))  # by the driving scales alone: far off


def test_a_calibration_with_braking_ratios_is_read_against_the_training_runs_driving_scales(twin_runs):
    """A calibration that fitted the drive's braking ratios has the driving torque per ampere
    for its scales: it is compared with the training runs' scales from a fit with braking
    ratios too, so a drive with k x the torque per ampere, calibrated so on the training
    pair's own runs, reads as the training runs do; against the one-scale fit's scales (a
    checkpoint from before) it does not."""
    from payloadid.identification import calibrate

    recs, masses = twin_runs
    net = ESTIMATORS["ffnn"](**FAST).fit(recs, masses)
    found = np.array([np.nan if x is None else x for x in net.summary_["drive_scales_braking"]], float)
    k = np.where(np.isfinite(found), [1.1, 0.9, 1.05, 0.95, 1.2, 0.85], 1.0)
    other = [stronger_drive(r, k) for r in recs]
    cal = calibrate(get_robot("ur5"), other[0], other[2], masses[2], braking=True, leave_one_out=False)
    assert cal.braking_ratio is not None
    plain = [o["mass_kg"] for o in net.predict(recs[3:])]
    got = [o["mass_kg"] for o in net.use_calibration(cal).predict(other[3:])]
    # within 0.4 g at 1 kg (the catalog prior in both fits keeps them from scaling exactly by k)
    np.testing.assert_allclose(got, plain, atol=1e-3)
    before = dict(net.summary_)
    del net.summary_["drive_scales_braking"]
    old = [o["mass_kg"] for o in net.use_calibration(cal).predict(other[3:])]
    net.summary_ = before  # against the one-scale fit's scales: 21 g off at 1 kg
    assert np.max(np.abs(np.array(old) - plain)) > 10 * np.max(np.abs(np.array(got) - plain))


def test_physics_fno_reads_against_the_unloaded_run_it_is_given_to_train_on(twin_runs):
    """Two 0 kg runs in the training set: fit(unloaded=) names the one the torque difference
    compares with and predict reads against by default (the other is an example at 0 kg);
    without it, the first. A run that is not among the recordings, or not at 0 kg, is refused
    in one sentence."""
    recs, masses = twin_runs  # 0, 1, 2, 0, 1, 2 kg
    settings = dict(robot="ur5", **{**FAST, "epochs": 1})
    first = ESTIMATORS["physics_fno"](**settings).fit(recs, masses)
    second = ESTIMATORS["physics_fno"](**settings).fit(recs, masses, unloaded=recs[3])
    for est, k in ((first, 0), (second, 3)):
        assert np.array_equal(est.unloaded_recording().signals["current"], recs[k].signals["current"])
        assert np.array_equal(est._reference_unloaded().signals["current"], recs[k].signals["current"])
    assert not np.array_equal(recs[0].signals["current"], recs[3].signals["current"])
    with pytest.raises(PayloadIDError, match="not one of the training recordings"):
        ESTIMATORS["physics_fno"](**settings).fit(recs[:3], masses[:3], unloaded=recs[3])
    with pytest.raises(PayloadIDError, match="labelled 1 kg, not 0 kg"):
        ESTIMATORS["physics_fno"](**settings).fit(recs, masses, unloaded=recs[1])


def test_physics_fno_on_another_robot_carries_how_far_its_joints_disagree(twin_runs):
    """On another robot (use_robot), where the correction is off, predict reads the run with each
    joint left out of its least squares in turn, and their jackknife is a part of the std
    (joints); with a known run, the joints' readings of both are divided first, so a part the
    joints share cancels. On the training robot there is no such part."""
    from payloadid.identification.choice import jackknife_cov
    from payloadid.neural.estimator import joint_spread

    recs, masses = twin_runs
    est = ESTIMATORS["physics_fno"](robot="ur5", **{**FAST, "epochs": 1}).fit(recs, masses)
    own = est.predict([recs[4]])[0]
    assert "joint_readings_kg" not in own and "joints" not in own.get("mass_std_parts_kg", {})
    est.use_robot("ur10e")  # the UR5 runs read through the UR10e's regressor: the joints disagree
    recs = [Recording(r.t, r.signals, {**r.meta, "robot": "ur10e"}, []) for r in recs]
    row = est.predict([recs[4]], unloaded=recs[0])[0]
    j = np.asarray(row["joint_readings_kg"])
    assert j.shape == (6,) and np.ptp(j) > 0
    want = np.sqrt(5 / 6 * np.sum((j - j.mean()) ** 2))
    assert row["mass_std_parts_kg"]["joints"] == pytest.approx(want, rel=1e-9)
    assert joint_spread(j) == pytest.approx(float(np.sqrt(jackknife_cov(j[:, None])[0, 0])), rel=1e-12)
    assert row["mass_std_kg"] >= row["mass_std_parts_kg"]["joints"]
    assert any("joints disagree" in w for w in row["warnings"])
    est.read_known(recs[5], 2.0, unloaded=recs[0])
    k = est.known_["joint_readings_kg"]
    known = est.predict([recs[4]], unloaded=recs[0])[0]
    assert known["mass_std_parts_kg"]["joints"] == pytest.approx(joint_spread(2.0 * j / np.asarray(k)), rel=1e-6)
    est.use_robot("ur5")
    est.read_known(None)
    assert "joint_readings_kg" not in est.predict([twin_runs[0][4]])[0]
