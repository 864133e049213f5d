import json

import numpy as np
import pytest

from payloadid.dynamics import Dynamics, is_physical, pseudo_inertia, to_vector
from payloadid.errors import PayloadIDError
from payloadid.excitation import ExcitationConfig, FourierTrajectory, design_excitation
from payloadid.identification import (
    METHODS, Calibration, GlobalParameters, NotFittedError, ParameterDifference, TorqueSolution, calibrate,
)
from payloadid.identification.crlb import crlb_difference
from payloadid.identification.physical import nearest_physical
from payloadid.recording import Dataset, read_recording
from payloadid.robots import get_robot
from payloadid.robots.spec import Link
from payloadid.sim import PROTOCOLS, Twin, TwinConfig, payload_link, simulate

PAYLOAD = payload_link(2.0, com=(0.01, -0.02, 0.06))


@pytest.fixture(scope="module")
def ur5():
    spec = get_robot("ur5")
    return spec, design_excitation(Dynamics(spec), ExcitationConfig(maxiter=10)).trajectory


@pytest.fixture(scope="module")
def ideal_seed2(tmp_path_factory):
    """The seed2-ur5 protocol on the ideal twin (links perturbed, every other effect off)."""
    out = tmp_path_factory.mktemp("seed2")
    cfg = TwinConfig.ideal().with_(perturbation=0.03)
    simulate(PROTOCOLS["seed2-ur5"], out, seed=3, cfg=cfg, workers=2)
    return Dataset(out)


def pick(ds, mass, rep):
    """Recording `rep` (0, 1, ...) of load `mass` (0: unloaded) in a protocol dataset."""
    idx = ds.index
    rows = idx[idx["mass"].isna()] if mass == 0 else idx[idx["mass"] == mass]
    return ds.load(sorted(rows["file"])[rep])


def true_spec(spec, rec):
    return spec.with_links([Link(l.name, t["mass"], tuple(t["com"]), tuple(t["inertia"]))
                            for l, t in zip(spec.links, rec.meta["true_links"])])


def test_every_method_recovers_the_payload_on_the_ideal_twin(ideal_seed2):
    spec = get_robot("ur5")
    unloaded = pick(ideal_seed2, 0, 0)
    reference = true_spec(spec, unloaded)
    loads = sorted(m for m in ideal_seed2.index["mass"].dropna().unique())
    assert loads == [0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0]
    for m in loads:
        rec = pick(ideal_seed2, m, 1)
        truth = rec.meta["payload"]
        exact = spec.torque_per_amp()  # the ideal twin's drive is the nominal one
        for est in (TorqueSolution(spec, gains=exact), ParameterDifference(spec, gains=exact),
                    GlobalParameters(spec, reference=reference, gains=exact)):
            est.fit(rec, unloaded)
            assert abs(est.mass_ - truth["mass"]) < 1e-4, (est.method, m, est.mass_)  # 0.1 g
            assert np.max(np.abs(est.com_ - truth["com"])) < 1e-4, (est.method, m, est.com_)  # 0.1 mm
            assert est.inertia_ is not None and est.physical_
            assert np.linalg.eigvalsh(pseudo_inertia(est.params_)).min() > 0
            assert np.allclose(est.inertia_, truth["inertia"], atol=5e-5), (est.method, m)  # ~2 % of Ixx


def test_gp_against_the_nominal_model_sees_the_link_errors(ideal_seed2):
    """GP compares with a model: with the nominal links (3 % off) it is visibly worse."""
    rec = pick(ideal_seed2, 2.0, 0)
    est = GlobalParameters("ur5").fit(rec)
    assert abs(est.mass_ - 2.0) > 1e-3
    assert any("nominal description" in w for w in est.warnings_)
    given = GlobalParameters("ur5").fit(rec, pick(ideal_seed2, 0.0, 0))
    assert given.mass_ == est.mass_ and any("does not use the unloaded run" in w for w in given.warnings_)


def test_gp_against_a_description_carries_that_descriptions_errors(ideal_seed2, monkeypatch):
    """GP's std holds the nominal description's own errors (reference_variance: each link's
    parameters to LINK_PRIOR of their scale): against the nominal links (3 % off on this
    twin) it covers the error, which the std without them does not; the estimate is the
    same (the errors are not in the rows' weights)."""
    from payloadid.identification import design

    spec = get_robot("ur10e")  # published: each link's mass to 10 % of itself, its COM to 10 % of its size
    var, links = design.reference_variance(spec), design.dynamics_for(spec).link_parameters().reshape(-1, 10)
    m, l2 = links[:, 0], (links[:, 4] + links[:, 6] + links[:, 9]) / (2 * links[:, 0])
    np.testing.assert_allclose(var[0:60:10], (0.1 * m) ** 2)
    np.testing.assert_allclose(var[1:60:10], (0.1 * m * np.sqrt(l2)) ** 2)
    np.testing.assert_allclose(var[9:60:10], (0.1 * m * l2) ** 2)
    assert np.all(var[66:] == 0)  # friction is not compared

    rec = pick(ideal_seed2, 2.0, 0)
    exact = get_robot("ur5").torque_per_amp()  # the ideal twin's drive is the nominal one: no gain error
    est = GlobalParameters("ur5", gains=exact).fit(rec)
    assert abs(est.mass_ - 2.0) <= 2 * est.mass_std_
    monkeypatch.setitem(design.LINK_PRIOR, "approximate", 0.0)  # the UR5's description is approximate
    without = GlobalParameters("ur5", gains=exact).fit(rec)
    assert without.mass_ == pytest.approx(est.mass_, abs=1e-12)
    assert abs(without.mass_ - 2.0) > 2 * without.mass_std_ and without.mass_std_ < est.mass_std_


@pytest.mark.parametrize("name", sorted(METHODS))
def test_estimator_contract(name, ur5):
    spec, traj = ur5
    cls = METHODS[name]
    est = cls(spec)
    params = est.get_params()
    assert "robot" in params and "signal" in params and "calibration" in params
    assert est.set_params(inertia="mass_com") is est and est.inertia == "mass_com"
    with pytest.raises(PayloadIDError, match="no setting"):
        est.set_params(colour="red")
    with pytest.raises(NotFittedError):
        est.result()
    assert not any(k.endswith("_") and not k.startswith("_") for k in vars(est))  # nothing learned yet
    twin = Twin(spec, TwinConfig.ideal(), seed=0)
    u, lo = twin.run(traj, None, run=0), twin.run(traj, PAYLOAD, run=1)
    assert est.fit(lo, u) is est
    for attr in ("mass_", "mass_std_", "com_", "com_std_", "params_", "cov_", "warnings_", "identified_"):
        assert hasattr(est, attr)
    assert est.params_.shape == (10,) and est.cov_.shape == (10, 10)
    assert est.inertia_ is None  # mass_com asked for
    out = json.loads(json.dumps(est.result()))
    for k in ("mass_kg", "mass_std_kg", "com_m", "inertia_kgm2", "method", "robot", "warnings"):
        assert k in out
    assert out["method"] == name and out["robot"] == "ur5" and len(out["com_m"]) == 3
    assert repr(est).startswith(cls.__name__ + "(")


def test_standard_error_matches_the_scatter_and_approaches_the_cramer_rao_bound(ur5):
    """Noise only: the reported standard error is honest and close to the physical limit.
    The friction-change part (a prior on friction this twin does not have) is left out: the
    bound is for the noise."""
    spec, traj = ur5
    cfg = TwinConfig.ideal().with_(current_noise=0.02)
    errs, stds = [], []
    for seed in range(4):
        twin = Twin(spec, cfg, seed=seed)
        u, lo = twin.run(traj, None, run=0), twin.run(traj, PAYLOAD, run=1)
        est = TorqueSolution(spec, gains=spec.torque_per_amp(), friction_change=0.0).fit(lo, u)  # exact drive
        errs.append(est.mass_ - 2.0)
        stds.append(est.mass_std_)
    bound = np.sqrt(crlb_difference(spec, lo, 0.02, spec.torque_per_amp(), unloaded=u)[0, 0])
    assert bound == pytest.approx(np.mean(stds), rel=0.3)
    assert np.mean(stds) >= 0.8 * bound  # an estimate claiming to beat the bound would be lying
    assert np.all(np.abs(errs) < 4 * np.array(stds))


def test_the_bound_for_correlated_noise_is_the_white_one_widened(ur5):
    """AR(1) current noise of lag-1 autocorrelation rho holds (1 + rho) / (1 - rho) times the
    white noise's power at the low frequencies a payload's torque lives at: the bound on
    the std widens by about the square root of that, and TS's stated std follows it."""
    spec, traj = ur5
    rho = 0.6
    twin = Twin(spec, TwinConfig.ideal().with_(current_noise=0.02, noise_ar1=rho), seed=3)
    u, lo = twin.run(traj, None, run=0), twin.run(traj, PAYLOAD, run=1)
    white = np.sqrt(crlb_difference(spec, lo, 0.02, spec.torque_per_amp(), unloaded=u)[0, 0])
    ar = np.sqrt(crlb_difference(spec, lo, 0.02, spec.torque_per_amp(), unloaded=u, ar1=rho)[0, 0])
    assert ar / white == pytest.approx(np.sqrt((1 + rho) / (1 - rho)), rel=0.1)
    est = TorqueSolution(spec, gains=spec.torque_per_amp(), friction_change=0.0).fit(lo, u)
    assert 0.8 * ar <= est.mass_std_ <= 2.0 * ar


def test_wls_beats_ols_when_joints_have_different_noise():
    """The KR20's torque per ampere spans 10x, so its joint torques have very different noise."""
    spec = get_robot("kuka_kr20")
    traj = design_excitation(Dynamics(spec), ExcitationConfig(maxiter=5)).trajectory
    twin = Twin(spec, TwinConfig.ideal().with_(current_noise=0.05), seed=1)
    u, lo = twin.run(traj, None, run=0), twin.run(traj, PAYLOAD, run=1)
    exact = spec.torque_per_amp()  # the ideal twin's drive: no gain uncertainty in the comparison
    ols = TorqueSolution(spec, weighting="ols", gains=exact).fit(lo, u)
    wls = TorqueSolution(spec, weighting="wls", gains=exact).fit(lo, u)
    assert ols.mass_ != wls.mass_
    assert wls.mass_std_ < 0.9 * ols.mass_std_  # 15 g against 19 g here
    assert abs(wls.mass_ - 2.0) < 4 * wls.mass_std_


def test_inertia_is_dropped_when_the_excitation_cannot_see_it(ur5):
    """Only shoulder and elbow move: a planar motion shows one axis of the inertia."""
    spec, traj = ur5
    a, b = traj.a.copy(), traj.b.copy()
    a[[0, 3, 4, 5]] = 0
    b[[0, 3, 4, 5]] = 0
    planar = FourierTrajectory(traj.q0, a, b, traj.period, traj.duration)
    twin = Twin(spec, TwinConfig.ideal(), seed=0)
    est = TorqueSolution(spec).fit(twin.run(planar, PAYLOAD, run=1), twin.run(planar, None, run=0))
    assert est.inertia_ is None and est.identified_ == [0, 1, 2, 3]
    assert any("condition number" in w for w in est.warnings_)
    assert abs(est.mass_ - 2.0) < 1e-3
    static = FourierTrajectory(traj.q0, 0 * a, 0 * b, traj.period, traj.duration)
    with pytest.raises(PayloadIDError, match="too little excitation"):
        TorqueSolution(spec).fit(twin.run(static, PAYLOAD, run=1), twin.run(static, None, run=0))


def test_swapped_runs_are_reported(ur5):
    spec, traj = ur5
    twin = Twin(spec, TwinConfig.ideal(), seed=0)
    u, lo = twin.run(traj, None, run=0), twin.run(traj, PAYLOAD, run=1)
    with pytest.raises(PayloadIDError, match="not heavier than the unloaded"):
        TorqueSolution(spec).fit(u, lo)


def test_calibration_with_a_reference_mass_removes_the_gain_error(ur5, tmp_path):
    """Drive constants 5 % off and unknown (raw TS is then wrong by up to ~5 %): calibrate
    with 1 kg, identify 3 kg."""
    spec, traj = ur5
    cfg = TwinConfig.ideal().with_(gain_error=0.05, current_noise=0.02)
    twin = Twin(spec, cfg, seed=2)
    u = twin.run(traj, None, run=0)
    ref = twin.run(traj, payload_link(1.0, (0.0, 0.01, 0.04)), run=1)
    unknown = twin.run(traj, payload_link(3.0, (0.02, 0.0, 0.08)), run=2)
    cal = calibrate(spec, u, ref, 1.0)
    path = tmp_path / "cal.json"
    cal.write(path)
    fixed = TorqueSolution(spec, calibration=path).fit(unknown, u)
    assert abs(fixed.mass_ - 3.0) < max(4 * fixed.mass_std_, 0.005)
    true_scale = twin.kt_true * twin.eta_motoring / spec.torque_per_amp()
    kept = np.array(cal.per_joint)
    assert kept[1:3].all()  # shoulder and elbow carry the payload's weight
    assert np.allclose(np.array(cal.scales)[kept], true_scale[kept], rtol=0.02)
    back = Calibration.read(path)
    assert back.robot == "ur5" and back.scales == cal.scales
    with pytest.raises(PayloadIDError, match="made for robot 'ur5', not 'ur10e'"):
        back.check_robot("ur10e")
    # a "reference" run that carries nothing (a second unloaded run given by mistake) is refused,
    # not written as a calibration whose scales ran to the fit's bound
    with pytest.raises(PayloadIDError, match="does not determine the torque per ampere"):
        calibrate(spec, u, twin.run(traj, None, run=3), 1.0)
    # a reference mass given ten times too large: the scales follow it, and the notes say so
    wrong = calibrate(spec, u, ref, 10.0, braking=False)
    assert wrong.common_scale > 5 and any("x the robot's drive figures" in n for n in wrong.notes)
    assert any("above the rated payload" in n for n in wrong.notes)
    assert not any(n.startswith("warning") for n in cal.notes)


def test_torque_dependent_friction_absorbs_a_braking_efficiency(ur5):
    """A drive 10 points less efficient braking than driving: its torque is k i (mean
    efficiency) plus a term in |i| sign(qd). With TS's torque-dependent friction columns the
    calibrated scales are the mean efficiency on every joint; without them they are not."""
    spec, traj = ur5
    twin = Twin(spec, TwinConfig.ideal().with_(efficiency_braking=0.8, current_noise=0.02), seed=4)
    u = twin.run(traj, None, run=0)
    ref = twin.run(traj, payload_link(1.0, (0.0, 0.01, 0.04)), run=1)
    expect = twin.kt_true * (twin.eta_motoring + twin.eta_braking) / 2 / spec.torque_per_amp()
    off = {}
    for lf in (True, False):
        cal = calibrate(spec, u, ref, 1.0, nuisance="load" if lf else "none", braking=False)
        kept = np.array(cal.per_joint)
        off[lf] = (np.abs(np.array(cal.scales) / expect - 1) / np.array(cal.scale_std))[kept]
    assert off[True].max() < 3.0
    assert off[False].max() > 3.0


def test_a_twin_given_braking_ratios_brakes_with_them_joint_by_joint(ur5):
    """TwinConfig.braking_ratios (a calibration's, as sim2real gives them): the twin's braking
    torque per ampere is its motoring one times each joint's ratio, which a calibration with
    braking ratios finds again; a ratio outside 0.2-5 or one too few is refused."""
    spec, traj = ur5
    given = (1.0, 1.15, 1.1, 1.2, 1.0, 1.0)
    twin = Twin(spec, TwinConfig.ideal().with_(braking_ratios=given, current_noise=0.02), seed=4)
    np.testing.assert_allclose(twin.eta_braking / twin.eta_motoring, given)
    u = twin.run(traj, None, run=0)
    ref = twin.run(traj, payload_link(1.0, (0.0, 0.01, 0.04)), run=1)
    cal = calibrate(spec, u, ref, 1.0, braking=True)
    ratio, std = np.array(cal.braking_ratio), np.array(cal.braking_ratio_std)
    assert np.all(np.abs(ratio - given) < 3 * std) and np.all(std[1:4] < 0.07)
    assert np.all(ratio[1:4] > 1.05)  # the three the payload loads most: told from 1
    with pytest.raises(PayloadIDError, match="braking_ratios"):
        TwinConfig(braking_ratios=(1.0, 6.0, 1.0, 1.0, 1.0, 1.0))
    with pytest.raises(PayloadIDError, match="braking_ratios"):
        TwinConfig(braking_ratios=(1.1,) * 5).per_joint(6)


def test_calibration_fits_the_drives_braking_ratio_where_the_data_asks_for_it(ur5, tmp_path):
    """A drive whose torque per ampere is 0.8 / 0.9 of itself where the current brakes: the
    calibration's braking ratios find it, its scales are the driving ones, and TS through it
    reads a new payload better than through one scale a joint. On a drive without the effect
    the held-out error does not ask for the ratios and they stay at 1; with the current noise
    off and doubled the ratios do not move beyond their std (the current is on the left of
    the fit, each row in the units it was measured in)."""
    spec, traj = ur5
    found = {}
    for noise in (0.0, 0.02, 0.04):
        twin = Twin(spec, TwinConfig.ideal().with_(efficiency_braking=0.8, current_noise=noise), seed=4)
        u = twin.run(traj, None, run=0)
        ref = twin.run(traj, payload_link(1.0, (0.0, 0.01, 0.04)), run=1)
        found[noise] = calibrate(spec, u, ref, 1.0, braking=True)  # the same model at every noise level
    cal = calibrate(spec, u, ref, 1.0)  # the default, at twice the noise
    assert cal.braking_ratio is not None and any(n.startswith("braking ratios:") and n.endswith("fitted")
                                                 for n in cal.notes)
    cal = found[0.02]
    ratio, std = np.array(cal.braking_ratio), np.array(cal.braking_ratio_std)
    expect = twin.eta_braking / twin.eta_motoring  # 0.8 / 0.9 on every joint
    sure = std < 0.06  # joints the payload loads enough to tell
    assert sure[1:4].all() and np.all(np.abs(ratio - expect)[sure] < 3 * std[sure])
    driving = twin.kt_true * twin.eta_motoring / spec.torque_per_amp()
    assert np.all(np.abs(np.array(cal.scales) / driving - 1)[:5] < 3 * np.array(cal.scale_std)[:5] / driving[:5])
    for noise in (0.0, 0.04):
        assert np.all(np.abs(np.array(found[noise].braking_ratio) - ratio)[sure] < 2 * std[sure]), noise
    twin = Twin(spec, TwinConfig.ideal().with_(efficiency_braking=0.8, current_noise=0.02), seed=4)
    u = twin.run(traj, None, run=0)
    ref = twin.run(traj, payload_link(1.0, (0.0, 0.01, 0.04)), run=1)
    unknown = twin.run(traj, payload_link(2.5, (0.02, 0.0, 0.07)), run=2)
    path = tmp_path / "cal.json"
    cal.write(path)
    back = Calibration.read(path)
    assert back.braking_ratio == cal.braking_ratio and len(back.drive_terms()[0][0]) == 2 * spec.dof
    with_ratio = TorqueSolution(spec, calibration=path).fit(unknown, u)
    one_scale = TorqueSolution(spec, calibration=calibrate(spec, u, ref, 1.0, braking=False)).fit(unknown, u)
    assert abs(with_ratio.mass_ - 2.5) < 2 * with_ratio.mass_std_
    assert abs(with_ratio.mass_ - 2.5) < abs(one_scale.mass_ - 2.5)
    plain = Twin(spec, TwinConfig.ideal().with_(current_noise=0.02), seed=4)  # one efficiency both ways
    cal = calibrate(spec, plain.run(traj, None, run=0), plain.run(traj, payload_link(1.0, (0.0, 0.01, 0.04)), run=1),
                    1.0)
    assert cal.braking_ratio is None and any(n.endswith("left at 1") for n in cal.notes)


@pytest.mark.parametrize("cls", [TorqueSolution, ParameterDifference])
def test_calibration_uncertainty_enters_the_standard_error(cls, ideal_seed2):
    """A common gain scale known to 1 % makes any mass estimate uncertain by 1 % of the mass
    on top of the noise: TS and PD both carry it into mass_std_."""
    spec = get_robot("ur5")
    u, rec = pick(ideal_seed2, 0.0, 0), pick(ideal_seed2, 2.0, 1)
    n = spec.dof
    cal = Calibration("ur5", [1.0] * n, [0.01] * n, [False] * n, 1.0, 0.01, 1.0,
                      nominal_torque_per_amp=list(spec.torque_per_amp()))
    bare = cls(spec, inertia="mass_com", gains=spec.torque_per_amp()).fit(rec, u)  # exact gains: no gain term
    with_cal = cls(spec, inertia="mass_com", calibration=cal).fit(rec, u)
    assert with_cal.mass_ == pytest.approx(bare.mass_, abs=1e-9)
    expected = np.hypot(bare.mass_std_, 0.01 * bare.mass_)
    assert with_cal.mass_std_ == pytest.approx(expected, rel=0.02)


def test_nearest_physical_body(rng):
    good = to_vector(1.5, [0.01, 0.02, 0.1], np.diag([0.004, 0.005, 0.002]))
    info = np.diag(rng.uniform(1, 100, 10))
    same, d = nearest_physical(good, info)
    assert d == 0 and np.array_equal(same, good)
    bad = good.copy()
    bad[4] = -0.02  # negative moment of inertia about x
    assert not is_physical(bad)
    fixed, d = nearest_physical(bad, info)
    assert is_physical(fixed) and d > 0
    # no physical point among random perturbations of the answer is closer in the metric
    dist = lambda x: np.sqrt((x - bad) @ info @ (x - bad))  # noqa: E731
    for _ in range(200):
        trial = fixed + 1e-3 * rng.standard_normal(10) * np.abs(fixed).max()
        if is_physical(trial):
            assert dist(trial) >= dist(fixed) - 1e-9


def test_real_ur10e_cross_validation(ur10e_data):
    """Calibrate on the first half of the aligned real pair, identify on the second."""
    from payloadid.signal import split_halves

    u = read_recording(ur10e_data / "ur-20_02_19_14harm50sec.csv")
    lo = read_recording(ur10e_data / "ur-20_02_19_14harm50secLoad.csv")
    halves = split_halves(u, lo)
    for a, b in ((0, 1), (1, 0)):  # and the other way round
        cal = calibrate("ur10e", *halves[a], 2.805)
        for cls in (TorqueSolution, ParameterDifference):
            est = cls("ur10e", calibration=cal).fit(halves[b][1], halves[b][0])
            assert abs(est.mass_ / 2.805 - 1) < 0.02, (cls.method, a, est.mass_)
            assert abs(est.mass_ - 2.805) <= 2 * est.mass_std_  # the stated std covers the error
            # a fit far from any rigid body is reported as it is, and says so
            assert est.physical_ or any("reported unprojected" in w for w in est.warnings_)
        # PD needs no common trajectory: an unloaded run of another day and excitation
        other = read_recording(ur10e_data / "ur-20_02_12-50sec_12harm.csv")
        est = ParameterDifference("ur10e", calibration=cal).fit(halves[b][1], other)
        assert abs(est.mass_ / 2.805 - 1) < 0.03, (a, est.mass_)


def test_an_identification_runs_blas_on_one_thread_and_gives_back_the_setting(ideal_seed2):
    """Inside a fit BLAS runs on one thread (small matrices: more threads only wait);
    the caller's setting is back afterwards, and the estimate is the one of the threads as set."""
    from threadpoolctl import threadpool_info

    from payloadid.identification.solve import one_blas_thread

    blas = lambda: [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]  # noqa: E731
    before = blas()
    inside = one_blas_thread(blas)()
    assert inside and set(inside) == {1} and blas() == before
    u, lo = pick(ideal_seed2, 0, 0), pick(ideal_seed2, 2.0, 0)
    est = TorqueSolution(get_robot("ur5"))
    plain = TorqueSolution.fit.__wrapped__(est, lo, u).mass_
    assert est.fit(lo, u).mass_ == pytest.approx(plain, rel=1e-9)


def test_a_recording_of_another_robot_with_the_same_joint_ranges_is_warned_of(ur5):
    """A UR5's runs identified as a UR10e (same joint ranges, other sizes): the arm's own torque
    is far from the model's, and TS says so; on the right robot it does not."""
    spec, traj = ur5
    twin = Twin(spec, TwinConfig(), seed=0)
    u, lo = twin.run(traj, None, run=0), twin.run(traj, PAYLOAD, run=1)
    right = TorqueSolution(spec).fit(lo, u)
    assert not any("is it a recording of this robot" in w for w in right.warnings_), right.warnings_
    wrong = TorqueSolution("ur10e", physical=False, allow_empty=True).fit(lo, u)
    hit = [w for w in wrong.warnings_ if "is it a recording of this robot" in w]
    assert len(hit) == 1 and "model of ur10e" in hit[0], wrong.warnings_


def test_the_coulomb_rate_column_is_the_time_derivative_of_the_coulomb_column():
    """coulomb_rate (in TS's friction block beside the Coulomb and viscous columns): joint j's
    d/dt tanh(qd_j / width) on row j, a lagged Coulomb change to first order, zero away from a
    reversal and finite at any speed."""
    from payloadid.identification.design import COULOMB_WIDTH, coulomb_rate

    t = np.linspace(0.0, 4.0, 40001)
    w = np.array([1.3, 2.1, 0.7])
    qd = np.column_stack([0.4 * np.sin(w[k] * t) + 0.05 * k for k in range(3)])  # reversals off the sine's zeros
    qdd = np.column_stack([0.4 * w[k] * np.cos(w[k] * t) for k in range(3)])
    col = coulomb_rate(qd, qdd)  # (N, 3, 3)
    assert col.shape == (len(t), 3, 3)
    np.testing.assert_array_equal(col[:, ~np.eye(3, dtype=bool)], 0.0)  # joint j's on row j alone
    numeric = np.gradient(np.tanh(qd / COULOMB_WIDTH), t, axis=0)
    np.testing.assert_allclose(np.diagonal(col, axis1=1, axis2=2)[1:-1], numeric[1:-1], atol=2e-3 * np.abs(numeric).max())
    far = np.abs(qd) > 10 * COULOMB_WIDTH
    assert np.abs(np.diagonal(col, axis1=1, axis2=2)[far]).max() < 1e-6 * np.abs(numeric).max()
    assert np.isfinite(coulomb_rate(np.full((1, 3), 50.0), np.ones((1, 3)))).all()  # no overflow at speed
