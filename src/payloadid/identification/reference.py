"""`calibrate`: gain scales from one or more reference-mass pairs, the nuisance terms chosen
by block cross-validation, and a leave-one-out check when several pairs are given."""

from __future__ import annotations

import numpy as np

from payloadid.errors import PayloadIDError
from payloadid.identification.calibration import (
    BRAKING, DRIVE_FACTOR, LOG_SCALE_BOUND, RATIO_PRIOR, Calibration, drive_prior, fit_scales,
)
from payloadid.identification.choice import CANDIDATES, FRICTION_CHANGE, NUISANCE, candidate_name
from payloadid.identification.design import as_spec, difference_design, dynamics_for
from payloadid.identification.solve import FULL, MASS_COM, one_blas_thread
from payloadid.identification.ts import TorqueSolution
from payloadid.recording.record import Recording  # noqa: F401 (the runs' type)
from payloadid.signal.prepare import SignalConfig, prepare_pair

# The common scale's std, as a share of it, above which the reference pairs determine nothing:
# with no torque of the reference in them, the prior alone (a factor e, 1 sd) holds it; a real
# pair determines it to within a few per cent.
UNDETERMINED = 0.5


def _as_list(x):
    return list(x) if isinstance(x, (list, tuple)) else [x]


@one_blas_thread
def calibrate(robot, unloaded, loaded, mass, signal: SignalConfig | None = None, inertia: str = "mass_com",
              per_joint_tol: float = 0.02, tracking_correction: bool = True, sources: dict | None = None,
              nuisance: str = "auto", ratio_prior: float | None = None, leave_one_out: bool = True,
              friction_change: float = FRICTION_CHANGE, braking: bool | str = BRAKING) -> Calibration:
    """Gain correction from reference pairs carrying known masses (kg): unloaded, loaded and
    mass each one value or lists of equal length (one pair per entry, e.g. several masses or
    days). inertia: the reference bodies' parameters besides the mass: 'mass_com' (a compact
    reference), 'full', or 'point' (a point mass at the flange origin). friction_change: the
    reference runs' unknown change of torque-dependent friction, carried in the scales'
    covariance (identification.choice). braking: fit the drive's braking ratio per joint too
    (calibration.fit_scales), which every later TS, PD and GP then applies; 'auto': where it
    lowers the held-out error of the chosen nuisance model by more than one standard error
    (both scored with that model's row weights), said in the notes."""
    us, ls, ms = _as_list(unloaded), _as_list(loaded), [float(m) for m in _as_list(mass)]
    if not (len(us) == len(ls) == len(ms)) or not us:
        raise PayloadIDError(f"calibrate needs one unloaded run, one loaded run and one mass per pair; got "
                             f"{len(us)}, {len(ls)} and {len(ms)}.")
    if not all(m > 0 for m in ms):
        raise PayloadIDError(f"every reference mass must be positive, got {ms} kg.")
    if inertia not in ("mass_com", "full", "point"):
        raise PayloadIDError(f"calibration inertia must be 'mass_com', 'full' or 'point', not {inertia!r}.")
    if nuisance not in NUISANCE:
        raise PayloadIDError(f"nuisance must be one of {', '.join(NUISANCE)}, not {nuisance!r}.")
    if braking not in (True, False, "auto"):
        raise PayloadIDError(f"braking must be true, false or 'auto', not {braking!r}.")
    spec = as_spec(robot)
    prior = ratio_prior if ratio_prior is not None else drive_prior(spec)
    if not prior > 0:
        raise PayloadIDError(f"ratio_prior must be positive, got {prior}.")
    cfg = signal or SignalConfig()
    k_nom = spec.torque_per_amp()
    dyn = dynamics_for(spec)
    designs, notes = [], []
    for u_rec, l_rec in zip(us, ls):
        u, lo, info = prepare_pair(u_rec, l_rec, cfg)
        designs.append(difference_design(dyn, u, lo, k_nom, tracking_correction))
        notes.append(f"{u_rec.meta.get('source', 'unloaded')} / {l_rec.meta.get('source', 'loaded')}: aligned with a "
                     f"lag of {info['lag_s']:.3f} s, position RMS {info['position_rms_rad']:.2g} rad")
    cols = {"full": FULL, "mass_com": MASS_COM, "point": [0]}[inertia]
    cands = NUISANCE[nuisance] or CANDIDATES
    if braking is True:  # the torque-dependent term and a braking ratio are one signature: not both
        cands = tuple(c for c in cands if not c[1]) or cands
    fits = {}
    for offset, load in sorted(cands, key=lambda c: c[1]):
        thetas = None
        if load:  # the torque-dependent columns are built for the body found without them
            if (offset, False) not in fits:
                fits[(offset, False)] = fit_scales(designs, ms, cols, offset, False, prior,
                                                   friction_change=friction_change, braking=braking is True)
            thetas = fits[(offset, False)].thetas
        fits[(offset, load)] = fit_scales(designs, ms, cols, offset, load, prior, thetas,
                                          friction_change=friction_change, braking=braking is True)
    best = min(cands, key=lambda c: fits[c].cv.sum())
    se = {c: float(np.std(fits[c].cv - fits[best].cv, ddof=1) * np.sqrt(len(fits[c].cv))) for c in cands}
    chosen = next(c for c in cands if fits[c].cv.sum() <= fits[best].cv.sum() + se[c])
    f = fits[chosen]
    if braking == "auto" and chosen[1] and nuisance != "auto":
        notes.append("braking ratios left at 1: the torque-dependent term was asked for, and the two are one signature")
        braking = False
    if braking == "auto":  # braking ratios instead of the torque-dependent term, scored on the chosen model's weights
        alt = (chosen[0], False)
        fb = fit_scales(designs, ms, cols, *alt, prior, friction_change=friction_change, braking=True,
                        score_weights=f.weights)
        gain = f.cv.sum() - fb.cv.sum()
        se_b = float(np.std(fb.cv - f.cv, ddof=1) * np.sqrt(len(f.cv)))
        braking = bool(gain > se_b)
        notes.append(f"braking ratios: held-out error {fb.cv.sum():.4g} with them, {f.cv.sum():.4g} without "
                     f"(standard error of the difference {se_b:.3g}); {'fitted' if braking else 'left at 1'}")
        if braking:
            f, chosen = fb, alt
    if not f.common_std < UNDETERMINED * f.common or np.any(np.abs(np.log(f.scales)) > 0.98 * LOG_SCALE_BOUND):
        raise PayloadIDError(
            f"the reference pair{'s do' if len(ms) > 1 else ' does'} not determine the torque per ampere (common "
            f"scale {f.common:.3g} +- {f.common_std:.3g} of the catalog's): the loaded run shows hardly any torque of "
            f"the {', '.join(f'{m:g}' for m in ms)} kg reference; check that it carries that mass and is not the "
            "unloaded run again.")
    if not 1 / DRIVE_FACTOR < f.common < DRIVE_FACTOR:
        notes.append(f"warning: the torque per ampere comes out {f.common:.3g}x the robot's drive figures, further "
                     f"than a drive is from its figures: check the reference mass ({', '.join(f'{m:g}' for m in ms)} "
                     "kg) and --robot.")
    over = [m for m in ms if m > spec.rated_payload]
    if over:
        notes.append(f"warning: a reference mass of {', '.join(f'{m:g}' for m in over)} kg is above the rated payload "
                     f"of {spec.title} ({spec.rated_payload:g} kg): check the reference mass.")
    std = np.sqrt(np.diag(f.cov))
    keep = std < per_joint_tol * f.scales
    weak = [str(j + 1) for j in np.flatnonzero(~keep)]
    if weak:
        notes.append(f"joints {', '.join(weak)}: this data does not determine their scale to {per_joint_tol:.0%}; "
                     f"the prior (gain ratios within {prior:.0%} of the common scale) holds them, and their "
                     "uncertainty is carried into every result")
    if braking:
        br_std = np.sqrt(np.diag(f.drive_cov)[len(f.scales):])
        notes.append("braking ratio (torque per ampere braking / driving) per joint: " + ", ".join(
            f"{b:.3f} +- {e:.3f}" for b, e in zip(f.braking, br_std)))
    name = candidate_name(*chosen)
    notes.append("nuisance terms chosen by block cross-validation: " + ", ".join(
        f"{candidate_name(*c)} {fits[c].cv.sum():.4g}" for c in cands) + f"; chosen {name}")
    cal = Calibration(
        robot=spec.name, scales=[float(x) for x in f.scales], scale_std=[float(x) for x in std],
        per_joint=[bool(x) for x in keep], common_scale=f.common, common_scale_std=f.common_std,
        reference_mass=ms[0], nominal_torque_per_amp=[float(x) for x in k_nom], data_sha256=dict(sources or {}),
        notes=notes, method=f"reference-mass ({inertia}, {len(ms)} pair{'s' if len(ms) > 1 else ''})",
        scale_cov=[[float(x) for x in row] for row in f.cov], nuisance=name, ratio_prior=prior,
        reference_masses=ms, signal=cfg.to_dict(),
        braking_ratio=None if not braking else [float(x) for x in f.braking],
        braking_ratio_std=None if not braking else [float(x) for x in br_std],
        drive_cov=None if not braking else [[float(x) for x in row] for row in f.drive_cov])
    if leave_one_out and len(ms) > 1:
        cal.leave_one_out = _leave_one_out(spec, us, ls, ms, cfg, inertia, per_joint_tol, tracking_correction,
                                           name, prior, friction_change, braking)
    return cal


def _leave_one_out(spec, us, ls, ms, cfg, inertia, tol, tracking, nuisance, prior, friction_change,
                   braking) -> list[dict]:
    """Each pair identified by TS with the calibration made from the others."""
    out = []
    for p in range(len(ms)):
        rest = [i for i in range(len(ms)) if i != p]
        cal = calibrate(spec, [us[i] for i in rest], [ls[i] for i in rest], [ms[i] for i in rest], cfg, inertia, tol,
                        tracking, nuisance=nuisance, ratio_prior=prior, leave_one_out=False,
                        friction_change=friction_change, braking=braking)
        est = TorqueSolution(spec, signal=cfg, calibration=cal, tracking_correction=tracking,
                             friction_change=friction_change).fit(ls[p], us[p])
        out.append({"pair": p, "mass_kg": ms[p], "estimate_kg": est.mass_, "std_kg": est.mass_std_,
                    "error_kg": est.mass_ - ms[p]})
    return out


__all__ = ["RATIO_PRIOR", "Recording", "calibrate"]
