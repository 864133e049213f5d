"""The model-mismatch suite: a family of twins whose effects differ in form, not only in size.

Each member is a robot, a set of twin settings that changes the form of one effect (or
several), a log rate and how the runs start. Every member is run the same way: one
unloaded run, one reference-mass run (40 % of the rated payload) and four unknown payloads
(10 %, 25 %, 50 % and 75 % of the rated payload, centres of mass off the flange axis), in
that order, so that joints warm across them. Identification defaults are chosen on the
whole family (benchmarks/bench_robust.py), never on the default twin alone.

Friction levels go up to those of a real UR10e (Coulomb about 4 % and viscous about 6 %
of rated torque per rad/s on the main axes; the public UR10e data set's identified
parameters), current noise to three times the default, gain errors to +-15 %.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

from payloadid.dynamics.model import Dynamics
from payloadid.errors import PayloadIDError
from payloadid.excitation.design import design_excitation
from payloadid.recording.dataset import index_row, write_index
from payloadid.recording.record import Recording
from payloadid.robots.catalog import get_robot
from payloadid.sim.config import TwinConfig
from payloadid.sim.protocols import design_config
from payloadid.sim.twin import Twin, payload_link

REFERENCE_FRACTION = 0.4
UNKNOWN_FRACTIONS = (0.1, 0.25, 0.5, 0.75)
UNKNOWN_COMS = ((0.02, -0.01, 0.06), (0.0, 0.03, 0.10), (-0.03, 0.0, 0.04), (0.01, 0.02, 0.12))  # m, flange frame
REFERENCE_COM = (0.0, 0.0, 0.05)


@dataclass(frozen=True)
class Member:
    name: str
    robot: str
    form: str  # what differs, in words
    config: dict = field(default_factory=dict)  # TwinConfig fields changed from the defaults
    rate: float | None = None  # log rate, Hz (None: the robot's)
    rests: tuple[float, float, float] = (0.0, 0.0, 0.0)  # s at rest before the unloaded, reference, unknown runs
    phase: float = 0.0  # s into the excitation where the runs start (nonzero: a velocity step at the onset)
    seed: int = 0

    def __post_init__(self):
        try:
            TwinConfig.from_settings(self.config)  # unknown or invalid settings fail here, naming the field
        except PayloadIDError as e:
            raise PayloadIDError(f"member {self.name}: {e}") from None

    def twin_config(self) -> TwinConfig:
        return TwinConfig(**self.config)


REAL_FRICTION = {"coulomb": 0.04, "viscous": 0.06}

SUITE: tuple[Member, ...] = (
    Member("ur5-default", "ur5", "the default twin", seed=1),
    Member("ur10e-default", "ur10e", "the default twin", seed=2),
    Member("ur10e-coulomb-viscous", "ur10e", "Coulomb + viscous only, at real UR10e levels",
           dict(REAL_FRICTION, stribeck=0.0, load_friction=0.0), seed=3),
    Member("ur10e-stribeck", "ur10e", "strong Stribeck hump (3 % of rated, 0.1 rad/s)",
           {"stribeck": 0.03, "stribeck_velocity": 0.1}, seed=4),
    Member("ur10e-load-friction", "ur10e", "friction 6 % of the joint torque", {"load_friction": 0.06}, seed=5),
    Member("ur5-asymmetric", "ur5", "Coulomb friction 40 % stronger one way than the other",
           {"friction_asymmetry": 0.4, "coulomb": 0.03}, seed=6),
    Member("ur10e-temp-between", "ur10e", "joints 30 K warmer after the first run",
           dict(REAL_FRICTION, temp_rise=30.0, temp_runs=1.0), seed=7),
    Member("ur10e-temp-within", "ur10e", "joints warm 10 K during each run",
           dict(REAL_FRICTION, temp_within_run=10.0), seed=8),
    Member("ur5-gains-15", "ur5", "per-joint gain errors up to +-15 %",
           {"gain_error": 0.15, "gain_distribution": "uniform"}, seed=9),
    Member("ur10e-gains-15", "ur10e", "per-joint gain errors up to +-15 %",
           {"gain_error": 0.15, "gain_distribution": "uniform"}, seed=10),
    Member("ur10e-braking", "ur10e", "braking efficiency 0.78 against 0.9 motoring", {"efficiency_braking": 0.78},
           seed=11),
    Member("ur5-equal-efficiency", "ur5", "the same efficiency motoring and braking", {"efficiency_braking": None},
           seed=12),
    Member("ur10e-noise-x3", "ur10e", "three times the current noise", {"current_noise": 0.06}, seed=13),
    Member("ur10e-noise-ar1", "ur10e", "current noise with lag-1 autocorrelation 0.9", {"noise_ar1": 0.9}, seed=14),
    Member("ur5-offsets", "ur5", "a current offset per joint and run (20 mA std)", {"current_offset": 0.02}, seed=15),
    Member("ur10e-lag-5ms", "ur10e", "current lags positions by 5 ms", {"current_lag": 0.005}, seed=16),
    Member("ur10e-lag-10ms", "ur10e", "current lags positions by 10 ms", {"current_lag": 0.010}, seed=17),
    Member("ur5-100hz-jitter", "ur5", "100 Hz log with 1 ms timestamp jitter", {"timing_jitter": 0.001}, rate=100.0,
           seed=18),
    Member("ur10e-500hz", "ur10e", "500 Hz log", rate=500.0, seed=19),
    Member("ur10e-rest-step", "ur10e", "a rest before the motion, of another length each run, and a velocity step "
           "at the onset", rests=(1.5, 0.6, 1.0), phase=2.0, seed=20),
    Member("kr20-default", "kuka_kr20", "another brand: KUKA KR 20, default twin", seed=21),
    Member("kr20-real-friction", "kuka_kr20", "KR 20 with strong Coulomb + viscous and load friction",
           dict(REAL_FRICTION, load_friction=0.04), seed=22),
    Member("gp7-asymmetric-lag", "yaskawa_gp7", "Yaskawa GP7, asymmetric friction and 5 ms current lag",
           {"friction_asymmetry": 0.3, "current_lag": 0.005}, seed=23),
    Member("ur10e-everything", "ur10e", "all at once: real friction levels, warming, gain errors, braking, "
           "correlated noise, offsets, lag, a rest and a step",
           dict(REAL_FRICTION, temp_within_run=5.0, gain_error=0.1, gain_distribution="uniform",
                efficiency_braking=0.82, noise_ar1=0.7, current_offset=0.01, current_lag=0.004),
           rests=(0.8, 1.2, 0.4), phase=1.0, seed=24),
)

MEMBERS = {m.name: m for m in SUITE}


def members_around(robot: str, cfg: TwinConfig, label: str = "fitted", seed: int = 100) -> tuple[Member, ...]:
    """Members drawn around a twin fitted to a real arm (payloadid fit-twin): the twin itself,
    its friction redrawn per joint at twice its run-to-run spread, its true gains redrawn
    +-5 % while the controller keeps its own (the drive ages, the controller's table does
    not), twice its noise, a rest with a velocity step at the onset; and, as a control, the
    twin without its run-to-run friction spread."""
    import numpy as np

    base = cfg.to_dict()
    rng = np.random.default_rng([seed, 271])
    n = len(cfg.coulomb_nm or cfg.noise_rest or cfg.gain_scales or ())
    out = [Member(f"{label}", robot, "the fitted twin", dict(base), seed=seed)]
    if cfg.coulomb_nm is not None:
        f = 1 + 2 * max(cfg.friction_spread, 0.05) * rng.standard_normal(n).clip(-2, 2)
        out.append(Member(f"{label}-friction-draw", robot, "the fitted twin, friction redrawn per joint",
                          dict(base, coulomb_nm=tuple(np.maximum(np.array(cfg.coulomb_nm) * f, 0)),
                               viscous_nms=tuple(np.maximum(np.array(cfg.viscous_nms) * f[::-1], 0))), seed=seed + 1))
    if cfg.gain_scales is not None:
        g = np.array(cfg.gain_scales) * (1 + rng.uniform(-0.05, 0.05, len(cfg.gain_scales)))
        out.append(Member(f"{label}-gains-draw", robot, "the fitted twin, true gains redrawn +-5 %",
                          dict(base, gain_scales=tuple(g)), seed=seed + 2))
    if cfg.noise_rest is not None:
        out.append(Member(f"{label}-noise-x2", robot, "the fitted twin, twice its current noise",
                          dict(base, noise_rest=tuple(2 * np.array(cfg.noise_rest)),
                               noise_moving=tuple(2 * np.array(cfg.noise_moving or cfg.noise_rest))), seed=seed + 3))
    out.append(Member(f"{label}-rest-step", robot, "the fitted twin, a rest before the motion and a velocity step",
                      dict(base), rests=(1.2, 0.5, 0.9), phase=1.5, seed=seed + 4))
    if cfg.friction_spread:  # a control: the same twin with friction that does not change between runs
        out.append(Member(f"{label}-no-spread", robot, "the fitted twin without its run-to-run friction spread",
                          dict(base, friction_spread=0.0), seed=seed))
    return tuple(out)


@lru_cache(maxsize=16)  # deterministic, and the slow part of a member's runs
def excitation(robot: str, duration: float, maxiter: int):
    return design_excitation(Dynamics(get_robot(robot)), design_config(duration, maxiter=maxiter)).trajectory


@dataclass
class MemberRuns:
    member: Member
    unloaded: Recording
    reference: Recording
    reference_mass: float
    unknown: list[Recording]
    masses: list[float]
    coms: list[tuple]


def run_member(member: Member, duration: float = 19.2, maxiter: int = 60, unknowns: int | None = None) -> MemberRuns:
    """The member's runs: unloaded, reference, unknowns (the first `unknowns` of them)."""
    spec = get_robot(member.robot)
    traj = excitation(member.robot, duration, maxiter)
    twin = Twin(spec, member.twin_config(), seed=member.seed)
    rated = spec.rated_payload
    fr = UNKNOWN_FRACTIONS[:unknowns]
    masses = [round(f * rated, 3) for f in fr]
    coms = list(UNKNOWN_COMS[:len(fr)])
    ref_mass = round(REFERENCE_FRACTION * rated, 3)
    kw = dict(rate=member.rate, scenario=f"stress/{member.name}", phase=member.phase)
    u = twin.run(traj, None, run=0, rest=member.rests[0], **kw)
    ref = twin.run(traj, payload_link(ref_mass, REFERENCE_COM), run=1, rest=member.rests[1], **kw)
    unk = [twin.run(traj, payload_link(m, c), run=2 + k, rest=member.rests[2], **kw)
           for k, (m, c) in enumerate(zip(masses, coms))]
    return MemberRuns(member, u, ref, ref_mass, unk, masses, coms)


def write_suite(out, members=None, duration: float = 19.2, progress=None, extra: tuple = ()) -> list[dict]:
    """The `stress` protocol of payloadid simulate: every member's runs as a dataset; extra:
    more members (e.g. members_around a fitted twin), run after the named ones."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    names = [m.name for m in SUITE] if members is None else list(members)
    unknown = [n for n in names if n not in MEMBERS]
    if unknown:
        raise PayloadIDError(f"unknown suite member(s) {', '.join(unknown)}; known: {', '.join(MEMBERS)}.")
    pool = dict(MEMBERS, **{m.name: m for m in extra})
    names += [m.name for m in extra]
    rows = []
    for n in names:
        r = run_member(pool[n], duration)
        recs = [("unloaded", r.unloaded, 0.0), ("reference", r.reference, r.reference_mass)]
        recs += [(f"unknown{k}", rec, m) for k, (rec, m) in enumerate(zip(r.unknown, r.masses))]
        for role, rec, m in recs:
            rec.meta["suite"] = {"member": n, "role": role, "form": r.member.form}
            name = f"{n}_{role}_m{m:07.3f}.parquet"
            rec.write_parquet(out / name)
            rows.append(dict(index_row(name, rec), member=n, role=role))
        if progress:
            progress(len(recs))
    write_index(out, rows, {"protocol": "stress", "members": names, "duration": duration})
    return rows


def suite_size(members=None) -> int:
    return (2 + len(UNKNOWN_FRACTIONS)) * len(members or SUITE)


__all__ = ["MEMBERS", "Member", "MemberRuns", "SUITE", "excitation", "members_around", "run_member", "suite_size",
           "write_suite"]
