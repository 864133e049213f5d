"""Twin settings. Every effect can be switched off; defaults and where they come from:

- links: each link's mass, centre of mass and inertia perturbed by `perturbation` (3 %
  relative; COM shifted by 3 % of 0.1 m), a typical spread between CAD and identified values;
  `links` / `armature` (fit-twin) replace the published ones before the perturbation.
- controller: nominal-model feedforward (the controller does not know the payload) plus PD
  with natural frequency 60 rad/s and damping 1, updated at 500 Hz (UR e-series servo rate;
  at 250 Hz this stiffness oscillates); MuJoCo integrates with RK4 at >= 500 Hz.
- drive: torque = current x Kt x gear x efficiency; true Kt differs from nominal by
  `gain_error` (2 %, typical torque-constant tolerance); efficiency the spec's (0.90 on UR) when
  the motor drives and 0.95 when it brakes (torque per ampere differs by the direction of
  power flow through the gear);
  current limited to 2.5x the rated torque's current.
- friction: Coulomb 1.5 % and Stribeck 0.5 % of rated torque (Stribeck velocity 0.05
  rad/s), viscous 0.5 % of rated torque per rad/s, plus a load term 2 % of the joint load
  torque (harmonic drives); friction falls 0.4 %/K as joints warm from 25 C towards 40 C
  over repeated runs (time constant 5 runs).
- sensors: current noise 0.02 A (std) and 1 mA quantisation, 19-bit encoders, timestamp
  jitter 0.1 ms, 0.2 % of samples dropped (seed 1 blames network fluctuation).
- joint elasticity (off by default): the first 3 joints' gears wind up 2 mrad at rated
  torque (harmonic drives of this size are specified at a few arc-minutes), with the rotor
  inertia on the motor side of the spring; damping ratio 0.1.
Figures not from a datasheet are engineering estimates for these classes of drives.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from payloadid.errors import PayloadIDError


def _is_number(x) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, (bool, np.bool_))


def _check_type(name: str, kind: str, v) -> None:
    """One sentence naming the setting when a twin file gives it the wrong kind of value
    (a comparison further on would fail with Python's own words)."""
    if v is None and kind.endswith("| None"):
        return
    base = kind.split(" |")[0]
    ok = {"bool": lambda: isinstance(v, (bool, np.bool_)),
          "int": lambda: isinstance(v, numbers.Integral) and not isinstance(v, (bool, np.bool_)),
          "float": lambda: _is_number(v) and math.isfinite(v), "str": lambda: isinstance(v, str),
          "tuple": lambda: isinstance(v, tuple) and all(
              _is_number(x) or (isinstance(x, tuple) and all(_is_number(y) for y in x)) for x in v)}[base]()
    if not ok:
        want = {"bool": "true or false", "int": "a whole number", "float": "a finite number", "str": "a name",
                "tuple": "a list of numbers"}[base]
        raise PayloadIDError(f"twin setting {name} must be {want}{' or null' if kind.endswith('| None') else ''}, "
                             f"got {list(v) if isinstance(v, tuple) else v!r}.")


@dataclass(frozen=True)
class TwinConfig:
    perfect_tracking: bool = False
    perturbation: float = 0.03
    control_rate: float = 500.0
    pd_frequency: float = 60.0
    pd_damping: float = 1.0
    pd_integral: float = 0.0  # rad/s: integral action ki = kp x this, frozen while the target rests (0: PD only)
    gain_error: float = 0.02
    efficiency_motoring: float | None = None  # None: the spec's efficiency
    efficiency_braking: float | None = 0.95  # None: the spec's efficiency
    current_limit_factor: float = 2.5
    friction: bool = True
    coulomb: float = 0.015
    stribeck: float = 0.005
    stribeck_velocity: float = 0.05
    viscous: float = 0.005
    load_friction: float = 0.02
    temperature_drift: bool = True
    temp_coefficient: float = 0.004
    temp_ambient: float = 25.0
    temp_rise: float = 15.0
    temp_runs: float = 5.0
    current_noise: float = 0.02
    current_quantum: float = 0.001
    encoder_bits: int = 19
    timing_jitter: float = 1e-4
    drop_rate: float = 0.002
    elasticity: bool = False
    elastic_deflection: float = 0.002  # rad of gear wind-up at rated torque: K = rated torque / this
    elastic_damping: float = 0.1  # damping ratio of the motor against the gear spring
    elastic_joints: int = 3  # the first N joints (the main axes) are elastic
    # Effects of other forms (the mismatch suite, payloadid.sim.suite); all off by default.
    gain_distribution: str = "normal"  # gain_error is the std (normal) or the half-width (uniform)
    friction_asymmetry: float = 0.0  # Coulomb friction (1 + a) in the positive direction, (1 - a) in the negative
    temp_within_run: float = 0.0  # K the joints warm during one run (friction falls along it)
    noise_ar1: float = 0.0  # lag-1 autocorrelation of the current noise at the log rate
    current_offset: float = 0.0  # A, std of a constant offset per joint and run
    current_lag: float = 0.0  # s, the current signal lags the positions by this much
    # A real arm's effects, per joint (payloadid fit-twin writes them; None / off by default).
    coulomb_nm: tuple | None = None  # N.m, instead of coulomb x rated torque
    viscous_nms: tuple | None = None  # N.m s/rad, instead of viscous x rated torque
    stribeck_nm: tuple | None = None  # N.m extra at zero speed, instead of stribeck x rated torque
    load_friction_joints: tuple | None = None  # share of |joint torque|, instead of load_friction
    friction_spread: float = 0.0  # relative std of each joint's friction, drawn per run
    stick: bool = False  # hard static friction (MuJoCo's no-slip pass): the arm stays where friction holds it
    noise_rest: tuple | None = None  # A, current noise std at standstill (instead of current_noise)
    noise_moving: tuple | None = None  # A, current noise std while the joint moves (default: noise_rest)
    noise_ar1_joints: tuple | None = None  # lag-1 autocorrelation per joint at the log rate (instead of noise_ar1)
    ripple_orders: tuple = (1.0, 2.0)  # torque ripple at these multiples of the gear ratio (cycles per joint rev)
    ripple_nm: tuple | None = None  # per joint: (sin, cos) N.m for each order, at phase gear ratio x order x q
    gain_scales: tuple | None = None  # true torque per ampere / nominal, per joint (instead of gain_error draws)
    # braking / motoring torque per ampere, per joint (a calibration's braking_ratio), instead of
    # efficiency_braking / efficiency_motoring
    braking_ratios: tuple | None = None
    controller_gain_scales: tuple | None = None  # the controller's own torque per ampere / nominal
    target_coulomb_nm: tuple | None = None  # the controller's friction compensation in its target current
    target_viscous_nms: tuple | None = None
    clock_period: float | None = None  # s: a logger of this mean period reading a controller of clock_tick
    clock_tick: float | None = None  # s, the controller period the time stamps fall on
    clock_jitter: float = 0.0  # s, std of the logger's wake-up time
    log_decimals: int | None = None  # every logged signal rounded to this many decimals (instead of the quanta)
    # The arm's own rigid body (fit-twin fits it from unloaded logs); None: the robot's published one.
    links: tuple | None = None  # per link: mass, COM x y z, inertia ixx iyy izz ixy ixz iyz about the COM
    armature: tuple | None = None  # kg m^2 per joint: reflected rotor inertia, instead of the spec's

    def __post_init__(self):
        for f in fields(self):  # JSON gives lists: store tuples (hashable, frozen)
            v = getattr(self, f.name)
            if isinstance(v, list):
                object.__setattr__(self, f.name, tuple(tuple(x) if isinstance(x, list) else x for x in v))
            _check_type(f.name, f.type, getattr(self, f.name))
        for k in ("coulomb_nm", "viscous_nms", "stribeck_nm", "load_friction_joints", "noise_rest", "noise_moving",
                  "target_coulomb_nm", "target_viscous_nms", "armature"):
            v = getattr(self, k)
            if v is not None and any(not x >= 0 for x in v):
                raise PayloadIDError(f"twin setting {k} must hold numbers that are not negative, got {list(v)}.")
        for k in ("gain_scales", "controller_gain_scales", "braking_ratios"):
            v = getattr(self, k)
            if v is not None and any(not 0.2 < x < 5 for x in v):
                raise PayloadIDError(f"twin setting {k} must hold ratios between 0.2 and 5, got {list(v)}.")
        if self.links is not None and any(len(l) != 10 or not all(math.isfinite(x) for x in l) for l in self.links):
            raise PayloadIDError("twin setting links needs 10 finite numbers per link (mass, COM x y z, inertia "
                                 "ixx iyy izz ixy ixz iyz).")
        if self.noise_ar1_joints is not None and any(not 0 <= x < 1 for x in self.noise_ar1_joints):
            raise PayloadIDError("twin setting noise_ar1_joints must hold numbers in [0, 1).")
        if self.ripple_nm is not None and any(len(r) != 2 * len(self.ripple_orders) for r in self.ripple_nm):
            raise PayloadIDError(f"twin setting ripple_nm needs a (sin, cos) pair per order in ripple_orders "
                                 f"({len(self.ripple_orders)}) for each joint.")
        if (self.clock_period is None) != (self.clock_tick is None):
            raise PayloadIDError("twin settings clock_period and clock_tick go together.")
        if self.clock_period is not None and not 0 < self.clock_tick <= self.clock_period:
            raise PayloadIDError("twin clock_tick must be positive and at most clock_period.")
        if self.friction_spread < 0 or self.clock_jitter < 0 or not 0 <= self.pd_integral <= self.pd_frequency:
            raise PayloadIDError("twin friction_spread and clock_jitter must not be negative, and pd_integral must "
                                 "lie between 0 and pd_frequency.")
        if self.log_decimals is not None and not 0 <= self.log_decimals <= 12:
            raise PayloadIDError(f"twin log_decimals must lie in 0-12, got {self.log_decimals}.")
        for k in ("perturbation", "gain_error", "coulomb", "stribeck", "viscous", "load_friction", "current_noise",
                  "current_quantum", "timing_jitter", "drop_rate", "temp_rise"):
            if getattr(self, k) < 0:
                raise PayloadIDError(f"twin setting {k} must not be negative, got {getattr(self, k)}.")
        if not self.control_rate > 0 or not self.pd_frequency > 0:
            raise PayloadIDError("twin control_rate and pd_frequency must be positive.")
        if self.elasticity and not (self.elastic_deflection > 0 and self.elastic_joints >= 1):
            raise PayloadIDError("twin elastic_deflection must be positive and elastic_joints at least 1.")
        if self.gain_distribution not in ("normal", "uniform"):
            raise PayloadIDError(f"twin gain_distribution must be 'normal' or 'uniform', not {self.gain_distribution!r}.")
        if not -1 < self.friction_asymmetry < 1 or not 0 <= self.noise_ar1 < 1:
            raise PayloadIDError("twin friction_asymmetry must lie in (-1, 1) and noise_ar1 in [0, 1).")
        if self.current_offset < 0 or self.current_lag < 0 or self.temp_within_run < 0:
            raise PayloadIDError("twin current_offset, current_lag and temp_within_run must not be negative.")
        if not 0 <= self.drop_rate < 0.5:
            raise PayloadIDError(f"twin drop_rate must lie in [0, 0.5), got {self.drop_rate}.")

    @classmethod
    def from_settings(cls, d: dict) -> "TwinConfig":
        """The configuration of these settings; an unknown name fails naming it."""
        bad = sorted(set(d) - set(cls.__dataclass_fields__))
        if bad:
            raise PayloadIDError(f"unknown twin settings {', '.join(bad)}.")
        return cls(**d)

    @classmethod
    def ideal(cls) -> "TwinConfig":
        """Every effect off and perfect tracking: the exact reference for identification tests."""
        return cls(perfect_tracking=True, perturbation=0.0, gain_error=0.0, efficiency_braking=None,
                   efficiency_motoring=None, friction=False, temperature_drift=False, current_noise=0.0,
                   current_quantum=0.0, encoder_bits=0, timing_jitter=0.0, drop_rate=0.0)

    def with_(self, **kw) -> "TwinConfig":
        return replace(self, **kw)

    def to_dict(self) -> dict:
        return asdict(self)

    def per_joint(self, dof: int) -> None:
        """Check that every per-joint setting has one entry per joint."""
        for k in ("coulomb_nm", "viscous_nms", "stribeck_nm", "load_friction_joints", "noise_rest", "noise_moving",
                  "noise_ar1_joints", "ripple_nm", "gain_scales", "controller_gain_scales", "braking_ratios",
                  "target_coulomb_nm", "target_viscous_nms", "links", "armature"):
            v = getattr(self, k)
            if v is not None and len(v) != dof:
                raise PayloadIDError(f"twin setting {k} has {len(v)} entries; the robot has {dof} joints.")
