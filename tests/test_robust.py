"""Identification on data it was not developed on: the mismatch suite, errors in variables,
model choice, damaged logs, the twin controller's stability."""

import numpy as np
import pytest
from numpy.lib.stride_tricks import sliding_window_view

from payloadid.dynamics import Dynamics
from payloadid.excitation import ExcitationConfig, design_excitation
from payloadid.identification import TorqueSolution, calibrate
from payloadid.identification.choice import OFFSET_SWITCH
from payloadid.recording import read_recording
from payloadid.robots import get_robot
from payloadid.signal import SignalConfig, prepare_pair
from payloadid.sim import Twin, TwinConfig, payload_link
from payloadid.sim.suite import MEMBERS, SUITE, run_member

PAYLOAD = payload_link(2.0, com=(0.01, -0.02, 0.06))


@pytest.fixture(scope="module")
def ur5_traj():
    spec = get_robot("ur5")
    return spec, design_excitation(Dynamics(spec), ExcitationConfig(maxiter=10)).trajectory


def test_the_suite_has_twenty_members_of_several_robots_and_forms():
    assert len(SUITE) >= 20
    assert {m.robot for m in SUITE} >= {"ur5", "ur10e", "kuka_kr20"}
    assert len({m.seed for m in SUITE}) == len(SUITE)  # fixed and distinct
    rates = {m.rate for m in SUITE}
    assert {100.0, 500.0} <= rates
    assert any(m.phase and m.rests[0] != m.rests[1] for m in SUITE)  # steps and different starts


@pytest.mark.parametrize("name", [m.name for m in SUITE])
def test_every_suite_member_generates_and_identifies(name):
    """A small version of each member (short excitation, one unknown): the runs carry the
    member's settings, and calibrate + TS give a finite mass near the truth."""
    m = MEMBERS[name]
    r = run_member(m, duration=9.6, maxiter=8, unknowns=1)
    assert r.unloaded.meta["scenario"] == f"stress/{name}"
    for k, v in m.config.items():
        assert r.unloaded.meta["twin"][k] == v
    cal = calibrate(m.robot, r.unloaded, r.reference, r.reference_mass)
    est = TorqueSolution(m.robot, calibration=cal).fit(r.unknown[0], r.unloaded)
    assert np.isfinite(est.mass_) and est.mass_std_ > 0
    assert abs(est.mass_ / r.masses[0] - 1) < 0.1, (name, est.mass_, r.masses[0])


def test_no_measured_signal_in_a_regressor_column(ur5_traj):
    """Errors in variables: with the torque-dependent term on and friction that grows with
    torque, the estimate must not move when the current noise is switched off or doubled
    (a column built from the measured current would absorb part of the right-hand side,
    and more of it the noisier the current)."""
    spec, traj = ur5_traj
    masses, stds = {}, {}
    for noise in (0.0, 0.02, 0.04):
        cfg = TwinConfig.ideal().with_(load_friction=0.04, efficiency_braking=0.8, current_noise=noise,
                                       friction=True, coulomb=0.02, viscous=0.01, stribeck=0.0)
        twin = Twin(spec, cfg, seed=5)
        u, lo = twin.run(traj, None, run=0), twin.run(traj, PAYLOAD, run=1)
        gains = twin.kt_true * (twin.eta_motoring + twin.eta_braking) / 2
        est = TorqueSolution(spec, gains=gains, nuisance="load").fit(lo, u)
        masses[noise], stds[noise] = est.mass_, est.mass_std_
    assert abs(masses[0.04] - masses[0.0]) < 2 * stds[0.04] + 1e-3, masses
    assert abs(masses[0.02] - masses[0.0]) < 2 * stds[0.02] + 1e-3, masses
    assert abs(masses[0.0] - 2.0) < 0.01


def test_a_term_the_data_does_not_support_is_left_out(ur5_traj):
    """No current offsets in the data: the cross-validation does not take the offset term,
    and its mass is within one standard error of the mass without it."""
    spec, traj = ur5_traj
    twin = Twin(spec, TwinConfig.ideal().with_(current_noise=0.02, perturbation=0.03), seed=7)
    u, lo = twin.run(traj, None, run=0), twin.run(traj, PAYLOAD, run=1)
    gains = twin.kt_true * twin.eta_motoring
    est = TorqueSolution(spec, gains=gains).fit(lo, u)
    assert "offset" not in est.choice_.chosen
    table = {row["nuisance"]: row for row in est.result()["nuisance"]["candidates"]}
    assert set(table) == {"none", "load", "offset", "offset+load"}
    assert abs(est.mass_ - table["none"]["mass_kg"]) <= est.mass_std_


def test_offsets_that_differ_between_runs_are_found():
    """The calibration's pair of this short version needs no offset; the unknown's does (its
    held-out error falls by more than OFFSET_SWITCH with one), so TS takes it and says so."""
    m = MEMBERS["ur5-offsets"]
    r = run_member(m, duration=9.6, maxiter=8, unknowns=1)
    cal = calibrate(m.robot, r.unloaded, r.reference, r.reference_mass)
    est = TorqueSolution(m.robot, calibration=cal).fit(r.unknown[0], r.unloaded)
    assert "offset" in est.choice_.chosen
    assert abs(est.mass_ - r.masses[0]) < 2 * est.mass_std_ + 0.005
    if "offset" not in cal.nuisance:
        assert any("current offset that changed between the runs" in w for w in est.warnings_)


def test_a_calibrated_fit_keeps_the_calibrations_nuisance_model_unless_the_offset_is_plain():
    """With a calibration TS keeps the nuisance model chosen where the mass was known; the
    other offset setting is taken only where it lowers the held-out error by more than
    OFFSET_SWITCH. Asymmetric friction is a form an offset only mimics."""
    m = MEMBERS["ur5-asymmetric"]
    r = run_member(m, duration=9.6, maxiter=8, unknowns=2)
    cal = calibrate(m.robot, r.unloaded, r.reference, r.reference_mass)
    for rec in r.unknown:
        est = TorqueSolution(m.robot, calibration=cal).fit(rec, r.unloaded)
        table = {row["nuisance"]: row for row in est.choice_.table}
        assert set(table) == ({"none", "offset"} if "load" not in cal.nuisance else {"load", "offset+load"})
        kept = table[cal.nuisance]
        other = next(row for name, row in table.items() if name != cal.nuisance)
        switch = other["cv_score"] < OFFSET_SWITCH * kept["cv_score"]
        assert est.choice_.chosen == (other["nuisance"] if switch else cal.nuisance)
        assert kept["admissible"] or switch
        chosen = table[est.choice_.chosen]
        assert chosen["chosen"] and abs(chosen["mass_kg"] - est.mass_) < 3 * est.mass_std_


def test_stated_std_parts_add_up_and_cover_the_noise(ur5_traj):
    """Noise only, eight seeds: |error| <= 2 std for at least seven (coverage), and the
    std is the sum in quadrature of its parts."""
    spec, traj = ur5_traj
    inside = 0
    for seed in range(8):
        twin = Twin(spec, TwinConfig.ideal().with_(current_noise=0.03), seed=seed)
        u, lo = twin.run(traj, None, run=0), twin.run(traj, PAYLOAD, run=1)
        est = TorqueSolution(spec, gains=twin.kt_true * twin.eta_motoring, inertia="mass_com").fit(lo, u)
        p = est.choice_.std_parts
        total = np.sqrt(p["statistical"] ** 2 + p["model"] ** 2 + p["calibration"] ** 2 + p["friction_change"] ** 2)
        assert est.mass_std_ == pytest.approx(total, rel=1e-6)
        assert p["statistical"] >= p["least_squares"] - 1e-12
        inside += abs(est.mass_ - 2.0) <= 2 * est.mass_std_
    assert inside >= 7


def test_friction_change_between_runs_is_in_the_std_and_never_moves_the_mass(ur5_traj):
    """Torque-dependent friction whose share changes from run to run (as the joints warm):
    the std allows for it along each run's |torque| sign(qd), in proportion to the setting;
    the estimate itself is the same with the part on or off."""
    spec, traj = ur5_traj
    cfg = TwinConfig.ideal().with_(current_noise=0.02, friction=True, coulomb=0.02, viscous=0.01, stribeck=0.0,
                                   load_friction=0.06, friction_spread=0.05)
    twin = Twin(spec, cfg, seed=11)
    u, lo = twin.run(traj, None, run=0), twin.run(traj, PAYLOAD, run=1)
    gains = twin.kt_true * twin.eta_motoring
    fits = {fc: TorqueSolution(spec, gains=gains, friction_change=fc, inertia="mass_com").fit(lo, u)
            for fc in (0.0, 0.005, 0.01)}
    assert fits[0.0].choice_.std_parts["friction_change"] == 0.0
    part = {fc: e.choice_.std_parts["friction_change"] for fc, e in fits.items()}
    assert part[0.005] > 0.1 * fits[0.0].mass_std_  # not negligible against the rest
    assert part[0.01] == pytest.approx(2 * part[0.005], rel=1e-9)
    assert fits[0.01].mass_ == fits[0.0].mass_
    assert fits[0.01].mass_std_ > fits[0.005].mass_std_ > fits[0.0].mass_std_


def test_rest_and_velocity_step_at_the_onset_are_dropped():
    m = MEMBERS["ur10e-rest-step"]
    r = run_member(m, duration=9.6, maxiter=8, unknowns=1)
    u, lo, info = prepare_pair(r.unloaded, r.unknown[0], SignalConfig())
    assert info["usable_s"] < r.unloaded.t[-1] - m.rests[0] + 0.1  # the rest (and the rows by it) are out
    assert np.all(np.max(np.abs(u.qd), axis=1) > 0.005)  # no row at rest remains
    cal = calibrate(m.robot, r.unloaded, r.reference, r.reference_mass)
    est = TorqueSolution(m.robot, calibration=cal).fit(r.unknown[0], r.unloaded)
    assert abs(est.mass_ / r.masses[0] - 1) < 0.02


def test_several_reference_pairs_with_leave_one_out(ur5_traj):
    spec, traj = ur5_traj
    twin = Twin(spec, TwinConfig(), seed=9)
    u = twin.run(traj, None, run=0)
    refs = [twin.run(traj, payload_link(m, (0.0, 0.01, 0.05)), run=1 + k) for k, m in enumerate((1.0, 2.0, 3.0))]
    cal = calibrate(spec, [u, u, u], refs, [1.0, 2.0, 3.0])
    assert cal.reference_masses == [1.0, 2.0, 3.0] and len(cal.leave_one_out) == 3
    for row in cal.leave_one_out:
        assert abs(row["error_kg"]) < 3 * row["std_kg"] + 0.005, row
    one = calibrate(spec, u, refs[0], 1.0)
    assert max(cal.scale_std) <= max(one.scale_std) + 1e-12  # more references, no less certain
    assert cal.signal == SignalConfig().to_dict()


def test_calibration_never_hides_a_joint_behind_a_silent_common_scale(ur5_traj):
    """Every joint has its own scale and std; a joint the reference hardly loads has a std
    near the prior's, carried into the scale covariance."""
    spec, traj = ur5_traj
    twin = Twin(spec, TwinConfig(), seed=3)
    u = twin.run(traj, None, run=0)
    ref = twin.run(traj, payload_link(1.0, (0.0, 0.0, 0.05)), run=1)
    cal = calibrate(spec, u, ref, 1.0)
    assert len(set(np.round(cal.scales, 9))) == spec.dof
    cov = np.array(cal.scale_cov)
    assert np.allclose(np.sqrt(np.diag(cov)), cal.scale_std)
    weak = ~np.array(cal.per_joint)
    assert weak.any() and np.all(np.array(cal.scale_std)[weak] < 1.5 * cal.ratio_prior * np.array(cal.scales)[weak])


def _bursts(rec):
    """Largest second difference of the commanded current, relative to its range, per joint:
    a controller alternating every sample makes it about 2."""
    i = rec["control_current"]
    d2 = i[2:] - 2 * i[1:-1] + i[:-2]
    return np.max(np.abs(d2), axis=0) / np.ptp(i, axis=0)


@pytest.mark.parametrize("robot", ["ur10e", "ur5"])
def test_the_twin_controller_is_stable_by_construction(robot):
    spec = get_robot(robot)
    traj = design_excitation(Dynamics(spec), ExcitationConfig(maxiter=5)).trajectory
    for friction in (True, False):
        twin = Twin(spec, TwinConfig(current_noise=0.0, current_quantum=0.0, friction=friction), seed=0)
        rec = twin.run(traj, None, run=0, rate=500.0)
        assert np.all(_bursts(rec) < 0.05), (robot, friction, _bursts(rec))
        d = np.diff(rec["control_current"], axis=0)
        alternating = sliding_window_view(d[1:] * d[:-1] < 0, 10, axis=0).all(axis=-1)
        big = sliding_window_view(np.abs(d[1:]) > 0.05 * np.ptp(rec["control_current"], axis=0), 10, axis=0).all(-1)
        assert not (alternating & big).any()
    assert twin.control_rate >= TwinConfig().control_rate


def _damage(src, dst, start=50, n=9):
    lines = src.read_text().splitlines()
    out = lines[:start]
    for k in range(n):
        f = lines[start + k].split(",")
        f[0] = str(float(f[0]) - 3.0)  # time jumps back
        f[9] = "1e154"
        out.append(",".join(f))
    dst.write_text("\n".join(out + lines[start + n:]) + "\n")
    return len(lines)


def test_a_damaged_log_is_repaired_and_reported(ur10e_data, tmp_path):
    """Nine corrupt rows near the start (time jumping back, 1e154): they are dropped with a
    report naming the lines and the gap, and the rest is used."""
    good = ur10e_data / "ur-20_02_19_14harm50secLoad.csv"
    bad = tmp_path / "damaged.csv"
    n = _damage(good, bad)
    rec = read_recording(bad)
    assert rec.n_samples == n - 9
    assert any("lines 51-59" in p and "9 rows dropped" in p and "gap" in p for p in rec.problems), rec.problems
    u = read_recording(ur10e_data / "ur-20_02_19_14harm50sec.csv")
    a = TorqueSolution("ur10e").fit(read_recording(good), u)
    b = TorqueSolution("ur10e").fit(rec, u)
    assert abs(a.mass_ - b.mass_) < a.mass_std_
    assert any("reader problem" in w for w in b.warnings_)


def test_a_log_with_too_little_good_data_fails_saying_how_much(ur10e_data, tmp_path):
    lines = (ur10e_data / "ur-20_02_19_14harm50sec.csv").read_text().splitlines()[:40]
    bad = tmp_path / "mostly_bad.csv"
    bad.write_text("\n".join(lines[:5] + [ln.replace(",", ",nan,", 1).rsplit(",", 1)[0] for ln in lines[5:]]) + "\n")
    from payloadid.errors import PayloadIDError

    with pytest.raises(PayloadIDError, match=r"35 of 40 rows are unusable and only 5 good rows remain"):
        read_recording(bad, format="ur31")


def test_a_recording_the_named_robot_cannot_make_is_warned(ur5_traj):
    from payloadid.identification.classical import recording_warnings
    from payloadid.recording import Recording

    spec, traj = ur5_traj
    rec = Twin(spec, TwinConfig.ideal(), seed=0).run(traj, None, run=0)
    assert recording_warnings(spec, rec) == []
    fast = Recording(rec.t, dict(rec.signals, qd=rec["qd"] * 10), dict(rec.meta))
    w = recording_warnings(spec, fast)
    assert len(w) == 1 and "x its velocity limit" in w[0] and "(--robot)" in w[0]


def test_held_out_scores_from_the_block_sums_equal_the_row_sums(rng):
    """The weighted fits score each held-out block from its Gram sums; the same score
    computed row by row, as the OLS path does."""
    from payloadid.identification.choice import block_fit
    from payloadid.identification.solve import time_blocks

    n, nv, p = 300, 6, 9
    a = rng.standard_normal((n * nv, p))
    b = a @ rng.standard_normal(p) + 0.3 * rng.standard_normal(n * nv)
    w = rng.uniform(0.5, 2.0, n * nv)
    blk, joint = time_blocks(n, nv), np.tile(np.arange(nv), n)
    fast = block_fit(a, b, w, w, blk, joint, nv, list(range(4)), "wls")
    rows = block_fit(a, b, w, w.copy(), blk, joint, nv, list(range(4)), "wls")  # not the same array: row sums
    assert np.allclose(fast.cv, rows.cv, rtol=1e-9)
    for k in range(int(blk.max()) + 1):  # and from first principles: fit without block k, predict it
        m = blk == k
        x = np.linalg.lstsq(a[~m] * np.sqrt(w[~m])[:, None], b[~m] * np.sqrt(w[~m]), rcond=None)[0]
        assert fast.cv[k] == pytest.approx(np.sum(w[m] * (b[m] - a[m] @ x) ** 2), rel=1e-8)


def test_the_stated_summary_std_uses_the_exact_derivative(rng):
    """Mass, COM and inertia about the COM from the 10-vector: the analytic Jacobian behind
    the stated std against central differences."""
    from payloadid.dynamics import to_vector
    from payloadid.identification.classical import _summary, _summary_jacobian

    for _ in range(5):
        p = to_vector(rng.uniform(0.3, 8.0), rng.normal(0, 0.1, 3), np.diag(rng.uniform(0.005, 0.05, 3)))
        p[5] += 0.002  # a product of inertia
        num = np.zeros((10, 10))
        for k in range(10):
            e = np.zeros(10)
            e[k] = 1e-6 * max(abs(p[k]), 1e-3)
            num[:, k] = (_summary(p + e) - _summary(p - e)) / (2 * e[k])
        assert np.allclose(_summary_jacobian(p), num, atol=1e-7)
