"""The digital twin: MuJoCo forward dynamics of a 'true' robot carrying a known payload.

The true robot is the nominal description (or the arm's own links, TwinConfig.links) with
perturbed links; the controller knows that description, not the perturbation. Nothing here
calls payloadid.dynamics: torques come from MuJoCo, so the identifier (Pinocchio) is checked
against an independent engine.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import mujoco

from payloadid.errors import PayloadIDError
from payloadid.excitation.fourier import FourierTrajectory
from payloadid.recording.record import Recording
from payloadid.robots.spec import Link, RobotSpec
from payloadid.sim.config import TwinConfig


MOVING_SPEED = 0.05  # rad/s: from here on a joint counts as moving (its current noise is noise_moving)
STABLE_LIMIT = 1.1  # largest eigenvalue of dt Kd M^-1 the twin's controller is allowed (2 diverges)


def payload_link(mass: float, com=(0.0, 0.0, 0.05), radius: float = 0.04, height: float = 0.1) -> Link:
    """A solid cylinder about the flange z axis, COM at com (flange frame)."""
    ixx = mass * (3 * radius**2 + height**2) / 12
    izz = mass * radius**2 / 2
    return Link("payload", float(mass), tuple(float(c) for c in com), (ixx, ixx, izz, 0.0, 0.0, 0.0))


def perturbed_spec(spec: RobotSpec, rel: float, seed: int) -> RobotSpec:
    """The 'true' robot: every link's mass, COM and inertia perturbed (seeded)."""
    if rel <= 0:
        return spec
    rng = np.random.default_rng([seed, 7919])
    links = []
    for l in spec.links:
        s_m, s_i = 1 + rel * rng.standard_normal(2).clip(-3, 3)
        com = np.array(l.com) + rel * 0.1 * rng.standard_normal(3)
        links.append(Link(l.name, l.mass * s_m, tuple(com), tuple(np.array(l.inertia) * s_i)))
    return spec.with_links(links)


def arm_spec(spec: RobotSpec, cfg: TwinConfig) -> RobotSpec:
    """The robot with the arm's own links and rotor inertias where the twin gives them."""
    if cfg.links is not None:
        spec = spec.with_links(Link(l.name, float(v[0]), tuple(map(float, v[1:4])), tuple(map(float, v[4:10])))
                               for l, v in zip(spec.links, cfg.links))
    if cfg.armature is not None:
        spec = replace(spec, joints=tuple(replace(j, armature=float(a)) for j, a in zip(spec.joints, cfg.armature)))
    return spec


def ar1(e: np.ndarray, rho) -> np.ndarray:
    """Unit-variance white noise e (time first) made AR(1) with lag-1 autocorrelation rho
    (per column): x[k] = rho x[k-1] + sqrt(1 - rho^2) e[k], x[0] = e[0]."""
    x = np.array(e, float)
    w = np.sqrt(1 - np.asarray(rho, float) ** 2)
    for k in range(1, x.shape[0]):
        x[k] = rho * x[k - 1] + w * x[k]
    return x


def _mj(spec: RobotSpec, payload: Link | None, dt: float):
    m = mujoco.MjModel.from_xml_string(spec.to_mjcf(payload=payload, timestep=dt))
    # the twin drives joints through qfrc_applied and has no geoms or sensors: skip those stages (about
    # 10 %), and island discovery (one chain is one island)
    for flag in ("ACTUATION", "CONTACT", "SENSOR", "MIDPHASE", "ISLAND"):  # (a flag older MuJoCo lacks: skipped)
        m.opt.disableflags |= getattr(mujoco.mjtDisableBit, f"mjDSBL_{flag}", 0)
    return m, mujoco.MjData(m)


def _push(d, force, site: int, body: int) -> None:
    """A world-frame force at the flange site, as MuJoCo's force and torque at the body's COM."""
    force = np.asarray(force, float)
    d.xfrc_applied[body, :3] = force
    d.xfrc_applied[body, 3:] = np.cross(d.site_xpos[site] - d.xipos[body], force)


def _inverse(m, d, q, qd, qdd) -> np.ndarray:
    out = np.empty_like(q)
    for k in range(q.shape[0]):
        d.qpos[:], d.qvel[:], d.qacc[:] = q[k], qd[k], qdd[k]
        mujoco.mj_inverse(m, d)
        out[k] = d.qfrc_inverse
    return out


class WithRest:
    """A trajectory held for `rest` seconds at its pose at time `phase`, then run from there.
    With a phase where the excitation is moving, the velocity steps at the onset, as on a
    robot whose program does not start at rest."""

    def __init__(self, traj: FourierTrajectory, rest: float, phase: float = 0.0):
        self.traj, self.rest, self.phase = traj, float(rest), float(phase)
        self.duration = traj.duration + self.rest

    def evaluate(self, t):
        t = np.asarray(t, float)
        q, qd, qdd = self.traj.evaluate(np.maximum(t - self.rest, 0.0) + self.phase)
        before = t < self.rest
        q0 = self.traj.evaluate(np.array([self.phase]))[0][0]
        q[before], qd[before], qdd[before] = q0, 0.0, 0.0
        return q, qd, qdd

    def to_dict(self) -> dict:
        return dict(self.traj.to_dict(), rest_before_s=self.rest, phase_s=self.phase)


class Twin:
    """One true robot (spec perturbed with seed) that can run excitations with payloads."""

    def __init__(self, spec: RobotSpec, cfg: TwinConfig | None = None, seed: int = 0):
        self.spec, self.cfg, self.seed = spec, cfg or TwinConfig(), seed
        self.cfg.per_joint(spec.dof)
        # the controller knows the arm's own rigid body where the twin gives it (a UR controller's
        # logged model torque follows its currents); the perturbation is what it does not know
        self.known_spec = known = arm_spec(spec, self.cfg)
        self.true_spec = perturbed_spec(known, self.cfg.perturbation, seed)
        rng = np.random.default_rng([seed, 104729])
        n = spec.dof
        c = self.cfg
        self.k_nominal = spec.torque_per_amp()
        eff = np.array([j.efficiency for j in spec.joints])
        self.eta_motoring = eff if c.efficiency_motoring is None else np.full(n, c.efficiency_motoring)
        self.eta_braking = eff if c.efficiency_braking is None else np.full(n, c.efficiency_braking)
        if c.braking_ratios is not None:  # braking torque per ampere = motoring x ratio
            self.eta_braking = self.eta_motoring * np.asarray(c.braking_ratios, float)
        kt = np.array([j.torque_constant * j.gear_ratio for j in spec.joints])
        draw = rng.standard_normal(n).clip(-3, 3)
        if c.gain_distribution == "uniform":
            draw = rng.uniform(-1.0, 1.0, n)
        self.kt_true = kt * (1 + c.gain_error * draw)
        if c.gain_scales is not None:  # motoring torque per ampere = nominal x scale
            self.kt_true = self.k_nominal * np.asarray(c.gain_scales) / self.eta_motoring
        # what the controller believes the torque per ampere is (its target current uses it)
        self.k_control = self.k_nominal * (1.0 if c.controller_gain_scales is None else np.asarray(c.controller_gain_scales))
        self.rated = spec.limits()["effort"]
        pick = lambda v, share: self.rated * share if v is None else np.asarray(v, float)  # noqa: E731
        self.fc_nm, self.fv_nm = pick(c.coulomb_nm, c.coulomb), pick(c.viscous_nms, c.viscous)
        self.fs_nm = pick(c.stribeck_nm, c.stribeck)
        self.lf = np.full(n, c.load_friction) if c.load_friction_joints is None else np.asarray(c.load_friction_joints)
        gear = np.array([j.gear_ratio for j in spec.joints])
        self.ripple_h = np.outer(c.ripple_orders, gear)  # (orders, n) cycles per joint revolution
        if c.ripple_nm is not None:
            r = np.asarray(c.ripple_nm, float).reshape(n, len(c.ripple_orders), 2)
            self.ripple_sin, self.ripple_cos = r[:, :, 0].T, r[:, :, 1].T  # (orders, n)
        else:
            self.ripple_sin = self.ripple_cos = None
        self.current_limit = self.cfg.current_limit_factor * self.rated / self.k_nominal
        self.dt = 1.0 / self.cfg.control_rate
        self.substeps = int(np.ceil(self.dt / 0.002 - 1e-9))  # RK4 at >= 500 Hz
        self.nominal_m, self.nominal_d = _mj(known, None, self.dt / self.substeps)
        # PD gains from the nominal mass matrix at the home pose
        d = self.nominal_d
        d.qpos[:] = spec.home
        mujoco.mj_forward(self.nominal_m, d)
        mm = np.zeros((n, n))
        mujoco.mj_fullM(self.nominal_m, d, mm)
        w, z = self.cfg.pd_frequency, self.cfg.pd_damping
        self.kp, self.kd = np.diag(mm) * w**2, np.diag(mm) * 2 * z * w
        # Stable by construction: the control rate is raised (by a whole factor, so logging
        # stays on control steps) until dt Kd M^-1 stays below STABLE_LIMIT on the home pose
        # and on poses drawn across the joint ranges.
        self.control_rate = self.cfg.control_rate
        if not self.cfg.perfect_tracking:
            lim = spec.limits()
            lo, hi = np.maximum(lim["lower"], -np.pi), np.minimum(lim["upper"], np.pi)
            poses = np.vstack([spec.home, np.random.default_rng([seed, 65537]).uniform(lo, hi, (20, n))])
            lam = self._loop_eigenvalue(poses)
            if lam > STABLE_LIMIT:
                self.control_rate *= int(np.ceil(lam / STABLE_LIMIT))
                self.dt = 1.0 / self.control_rate
                self.substeps = int(np.ceil(self.dt / 0.002 - 1e-9))
                self.nominal_m, self.nominal_d = _mj(known, None, self.dt / self.substeps)
        if self.cfg.elasticity and not self.cfg.perfect_tracking:
            self._setup_elasticity()

    def _setup_elasticity(self):
        """Gear springs on the first joints: K = rated torque / deflection; the rotor inertia
        (the spec's armature) moves to the motor side. The link side must resolve the spring,
        so RK4 substeps are chosen from its natural frequency (omega dt <= 0.5)."""
        c, spec = self.cfg, self.spec
        ne = min(c.elastic_joints, spec.dof)
        self.elastic = np.arange(ne)
        self.k_spring = self.rated[:ne] / c.elastic_deflection
        self.rotor = np.array([j.armature for j in self.known_spec.joints[:ne]])
        if np.any(self.rotor <= 0):
            raise PayloadIDError(f"robot {spec.name}: joint elasticity needs a rotor inertia (armature) on the "
                                 f"first {ne} joints.")
        self.c_spring = 2 * c.elastic_damping * np.sqrt(self.k_spring * self.rotor)
        # Above the gear resonance the controller sees only the rotor: its velocity gain must be
        # resolved by the control period (real drives close an inner loop at several kHz).
        ratio = self.kd[:ne] * self.dt / self.rotor
        if ratio.max() > 1.0:
            j = int(np.argmax(ratio))
            raise PayloadIDError(
                f"robot {spec.name}: joint elasticity with a {c.control_rate:g} Hz controller is unstable at "
                f"{spec.joints[j].name} (velocity gain x period / rotor inertia = {ratio[j]:.2g} > 1); raise the twin's "
                f"control_rate to at least {c.control_rate * ratio.max():.0f} Hz.")
        m, d = _mj(self.true_spec, None, self.dt)
        m.dof_armature[:ne] = 0.0
        d.qpos[:] = spec.home
        mujoco.mj_forward(m, d)
        mm = np.zeros((spec.dof, spec.dof))
        mujoco.mj_fullM(m, d, mm)
        # rotor against link through the spring: omega^2 = K (1 / rotor + 1 / link inertia)
        omega = np.sqrt(self.k_spring * (1 / self.rotor + 1 / np.diag(mm)[:ne])).max()
        self.substeps = max(self.substeps, int(np.ceil(omega * self.dt / 0.5)))

    def _loop_eigenvalue(self, poses) -> float:
        """Largest |eigenvalue| of dt Kd M(q)^-1 over the poses: explicit velocity feedback
        diverges above 2 and rings well before."""
        m, d = self.nominal_m, self.nominal_d
        n = self.spec.dof
        mm = np.zeros((n, n))
        worst = 0.0
        for q in poses:
            d.qpos[:] = q
            mujoco.mj_forward(m, d)
            mujoco.mj_fullM(m, d, mm)
            ev = np.linalg.eigvals(self.dt * np.diag(self.kd) @ np.linalg.inv(mm))
            worst = max(worst, float(np.max(np.abs(ev))))
        return worst

    def temperature(self, run: int) -> float:
        if not self.cfg.temperature_drift:
            return self.cfg.temp_ambient
        return self.cfg.temp_ambient + self.cfg.temp_rise * (1 - np.exp(-run / self.cfg.temp_runs))

    def friction(self, qd: np.ndarray, load: np.ndarray, scale) -> np.ndarray:
        """Joint friction torque along a known motion (perfect-tracking mode), times `scale` (the
        run's friction scale per joint, run_friction_scales). The forward
        simulation hands Coulomb and viscous friction to MuJoCo (frictionloss, damping) so
        they stay stable, and applies the Stribeck and load terms in its control loop."""
        c = self.cfg
        if not c.friction:
            return np.zeros_like(qd)
        fc = self.fc_nm + self.fs_nm * np.exp(-(qd / c.stribeck_velocity) ** 2) + self.lf * np.abs(load)
        return scale * (fc * np.tanh(qd / 0.01) + self.fv_nm * qd)

    def ripple(self, q: np.ndarray) -> np.ndarray:
        """Position-periodic torque the motor must overcome (cogging and gear meshing), (..., n)."""
        if self.ripple_sin is None:
            return np.zeros_like(q)
        ph = self.ripple_h * q[..., None, :]  # (..., orders, n)
        return (self.ripple_sin * np.sin(ph) + self.ripple_cos * np.cos(ph)).sum(-2)

    def compensation(self, qd: np.ndarray) -> np.ndarray:
        """The controller's friction compensation added to its feedforward (N.m at the joint)."""
        c = self.cfg
        out = np.zeros_like(qd)
        if c.target_coulomb_nm is not None:
            out = out + np.asarray(c.target_coulomb_nm) * np.tanh(qd / 0.01)
        if c.target_viscous_nms is not None:
            out = out + np.asarray(c.target_viscous_nms) * qd
        return out

    def run_friction_scales(self, runs, temps) -> np.ndarray:
        """(runs, n): temperature and, with friction_spread, a per-run draw for each joint."""
        n = self.spec.dof
        out = np.array([[self.friction_scale(t)] * n for t in temps])
        if self.cfg.friction_spread:
            for r, run in enumerate(runs):
                z = np.random.default_rng([self.seed, run, 30011]).standard_normal(n).clip(-3, 3)
                out[r] *= np.maximum(1 + self.cfg.friction_spread * z, 0.05)
        return out

    def friction_scale(self, temp: float) -> float:
        return 1 - self.cfg.temp_coefficient * (temp - self.cfg.temp_ambient)

    def run(self, traj: FourierTrajectory, payload: Link | None, run: int = 0, rate: float | None = None,
            scenario: str = "custom", flange_force=None, rest: float = 0.0, phase: float = 0.0) -> Recording:
        """One run. flange_force: None or a function of time (s) giving a world-frame force (N, (3,))
        applied at the flange, e.g. a polishing contact. rest: seconds held at the first pose
        before the trajectory starts, from its pose at time phase (see WithRest)."""
        if rest > 0 or phase:
            traj = WithRest(traj, rest, phase)
        return self.run_batch(traj, [payload], [run], rate, scenario, [flange_force])[0]

    def run_batch(self, traj: FourierTrajectory, payloads: list, runs: list[int], rate: float | None = None,
                  scenario: str = "custom", flange_forces: list | None = None) -> list[Recording]:
        """Several runs of one trajectory stepped in lockstep, so that the controller's numpy
        work is shared (the runs differ in payload, temperature, noise and force)."""
        c, spec = self.cfg, self.spec
        rate = rate or spec.sample_rate
        nb = len(payloads)
        forces = flange_forces or [None] * nb
        if c.clock_period is not None:  # log on the controller's ticks; each run's logger picks its stamps
            steps_per_log = max(1, int(round(c.clock_tick / self.dt)))
            n_log = int(traj.duration / (steps_per_log * self.dt))
        else:
            steps_per_log = max(1, int(round(self.control_rate / rate)))
            n_log = int(round(traj.duration * rate))
        t_ctrl = np.arange(n_log * steps_per_log) * self.dt
        qt, qdt, qddt = traj.evaluate(t_ctrl)
        tau_nom = _inverse(self.nominal_m, self.nominal_d, qt, qdt, qddt)  # what the controller knows
        tau_ff = tau_nom + self.compensation(qdt)  # its feedforward: rigid body and its friction model
        temps = [self.temperature(r) for r in runs]
        fscale = self.run_friction_scales(runs, temps)
        sims = [_mj(self.true_spec, p, self.dt / self.substeps) for p in payloads]
        n = spec.dof
        log_idx = np.arange(n_log) * steps_per_log
        q_log, qd_log, i_cmd = (np.empty((nb, n_log, n)) for _ in range(3))
        if c.perfect_tracking:
            for r, (m, d) in enumerate(sims):
                f = forces[r]
                if f is not None:
                    raise ValueError("flange forces need the tracking controller (perfect_tracking=False).")
                ql, qdl = qt[log_idx], qdt[log_idx]
                tau_rigid = _inverse(m, d, ql, qdl, qddt[log_idx])
                tau = tau_rigid + self.friction(qdl, tau_rigid, fscale[r]) + self.ripple(ql)
                q_log[r], qd_log[r], i_cmd[r] = ql, qdl, self._current_for(tau, qdl)
        else:
            self._track(sims, forces, fscale, t_ctrl, qt, qdt, tau_ff, steps_per_log, q_log, qd_log, i_cmd)
        grid = steps_per_log * self.dt
        targets = (qt[log_idx], qdt[log_idx], qddt[log_idx], tau_nom[log_idx], tau_ff[log_idx])
        return [self._record(traj, payloads[r], runs[r], rate, grid, scenario, temps[r], q_log[r], qd_log[r],
                             i_cmd[r], *targets) for r in range(nb)]

    def _track(self, sims, forces, fs, t_ctrl, qt, qdt, tau_ff, steps_per_log, q_log, qd_log, i_cmd):
        c = self.cfg
        nb, n = len(sims), self.spec.dof
        elastic = c.elasticity
        for (m, d), f in zip(sims, fs):  # fs: (nb, n) friction scale of each run and joint
            if c.friction:  # implicit Coulomb (constraint solver: it sticks at standstill) and viscous damping
                m.dof_frictionloss[:] = f * self.fc_nm
                m.dof_damping[:] = f * self.fv_nm
                if c.stick:  # no creep while stuck: the soft friction constraint is made hard
                    m.opt.noslip_iterations = 10
            if elastic:  # MuJoCo's joint spring pulls the link towards the motor's position
                m.dof_armature[self.elastic] = 0.0
                m.jnt_stiffness[self.elastic] = self.k_spring
            d.qpos[:], d.qvel[:] = qt[0], qdt[0]
            mujoco.mj_forward(m, d)
        if elastic:
            ej, ks, cs, rot = self.elastic, self.k_spring, self.c_spring, self.rotor
            th, om = np.tile(qt[0, ej], (nb, 1)), np.tile(qdt[0, ej], (nb, 1))  # motor side, link units
            # start wound up against the static load so the run does not begin with a jolt
            th = th + np.array([d.qfrc_bias[ej] for d in (sd for _, sd in sims)]) / ks
            for (m, _), t0 in zip(sims, th):
                m.qpos_spring[ej] = t0
            h = self.dt / self.substeps
            denom = 1 + h * cs / rot + h**2 * ks / rot
        else:
            ej = th = om = denom = None
        kp, kd, ilim = self.kp / self.k_control, self.kd / self.k_control, self.current_limit
        ki = kp * c.pd_integral if c.pd_integral else None
        integ = np.zeros((nb, n))
        i_ff = tau_ff / self.k_control
        k_mot, k_brk = self.kt_true * self.eta_motoring, self.kt_true * self.eta_braking
        stri, inv_vs, lf = fs * self.fs_nm, 1.0 / c.stribeck_velocity, fs * self.lf
        fric = c.friction
        asym = fs * self.fc_nm * c.friction_asymmetry  # (nb, n): sign-independent part while moving
        ripple = self.ripple_sin is not None
        # warming within the run: friction falls along it (MuJoCo's Coulomb and viscous are set for its start)
        warm = (c.temp_coefficient * c.temp_within_run * t_ctrl / max(t_ctrl[-1], 1e-9)
                if fric and c.temp_within_run else None)
        cv_c, cv_v = self.fc_nm, self.fv_nm
        tanh, exp, where, lo, hi = np.tanh, np.exp, np.where, np.maximum, np.minimum

        def clamp(v):  # to the current limit (np.clip's wrapper costs 3 us a call)
            return hi(lo(v, -ilim), ilim)

        datas = [d for _, d in sims]
        models = [m for m, _ in sims]
        push = [(d.qpos, d.qvel, d.qfrc_applied) for d in datas]
        pushed = [f is not None for f in forces]
        site = [m.site("flange").id for m in models]
        body = [m.site_bodyid[k] for m, k in zip(models, site)]
        if any(pushed):  # the payload is welded to the flange: push on the body that carries it
            body = [m.body("payload").id if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "payload") >= 0 else b
                    for m, b in zip(models, body)]
        qpos, qvel = np.empty((nb, n)), np.empty((nb, n))
        sub = self.substeps
        step = mujoco.mj_step
        # hot loop: numpy on (runs, joints) arrays; Stribeck and load friction (Coulomb and viscous are MuJoCo's)
        for s in range(len(t_ctrl)):
            for r, (p, v, _) in enumerate(push):
                qpos[r], qvel[r] = p, v
            if elastic:  # the controller feeds back the motor encoders (collocated, as drives do)
                fpos, fvel = qpos.copy(), qvel.copy()
                fpos[:, ej], fvel[:, ej] = th, om
            else:
                fpos, fvel = qpos, qvel
            err = qt[s] - fpos
            i = i_ff[s] + kp * err + kd * (qdt[s] - fvel)
            if ki is not None:  # integral action, clamped to the current limit and frozen while the target
                # rests (drives hold their integrator in position, so a stuck arm does not hunt)
                integ = clamp(integ + where(qdt[s] != 0.0, ki * err * self.dt, 0.0))
                i = i + integ
            i = clamp(i)
            tau_m = i * where(i * fvel >= 0, k_mot, k_brk)
            if fric:
                x = qvel * inv_vs
                sg = tanh(qvel * 20.0)
                tau = tau_m - (stri * exp(-x * x) + lf * abs(tau_m)) * sg
                if c.friction_asymmetry:
                    tau = tau - asym * abs(sg)
                if warm is not None:  # friction lowered by warm[s] (relative) since the start
                    tau = tau + warm[s] * (cv_c * sg + cv_v * qvel)
            else:
                tau = tau_m
            if ripple:
                tau = tau - self.ripple(qpos)
            if s % steps_per_log == 0:
                k = s // steps_per_log
                q_log[:, k], qd_log[:, k], i_cmd[:, k] = qpos, qvel, i
            if elastic:
                self._elastic_substeps(models, datas, push, pushed, forces, t_ctrl[s], site, body, tau, th, om,
                                       denom, qpos, qvel)
                continue
            for r, (_, _, qf) in enumerate(push):
                qf[:] = tau[r]
                if pushed[r]:
                    _push(datas[r], forces[r](t_ctrl[s]), site[r], body[r])
                step(models[r], datas[r], sub)

    def _elastic_substeps(self, models, datas, push, pushed, forces, t, site, body, tau, th, om, denom, qpos, qvel):
        """One control step with gear springs: per RK4 substep, the rotor (implicit Euler, stiff)
        and then the links (MuJoCo; the spring is its joint stiffness towards the rotor)."""
        ej, ks, cs, rot = self.elastic, self.k_spring, self.c_spring, self.rotor
        h = self.dt / self.substeps
        for _ in range(self.substeps):
            for r, (p, v, _) in enumerate(push):
                qpos[r], qvel[r] = p, v
            qe, ve = qpos[:, ej], qvel[:, ej]
            om[:] = (om + h / rot * (tau[:, ej] - ks * (th - qe) + cs * ve)) / denom
            th += h * om
            for r, (_, _, qf) in enumerate(push):
                models[r].qpos_spring[ej] = th[r]
                qf[:] = tau[r]
                qf[ej] = cs * (om[r] - ve[r])  # gear damping; the motor torque acts on the rotor
                if pushed[r]:
                    _push(datas[r], forces[r](t), site[r], body[r])
                mujoco.mj_step(models[r], datas[r], 1)

    def _clock(self, n_grid: int, grid: float, rng) -> np.ndarray:
        """The grid samples a logger of mean period clock_period (and jitter) keeps: it reads the
        latest controller tick, so steps are whole ticks, e.g. 10 ms with a 12 ms step every few
        samples for a 10.7 ms logger on 2 ms ticks."""
        c = self.cfg
        k = np.arange(int(n_grid * grid / c.clock_period))
        wake = k * c.clock_period + c.clock_jitter * rng.standard_normal(k.size)
        return np.unique(np.clip(np.ceil(wake / grid - 1e-9), 0, n_grid - 1).astype(int))

    def _noise(self, qd: np.ndarray, rng) -> np.ndarray:
        """Current noise: AR(1) in time with its lag-1 autocorrelation, std from standstill to moving."""
        c, n = self.cfg, self.spec.dof
        rest = np.full(n, c.current_noise) if c.noise_rest is None else np.asarray(c.noise_rest)
        moving = rest if c.noise_moving is None else np.asarray(c.noise_moving)
        rho = np.full(n, c.noise_ar1) if c.noise_ar1_joints is None else np.asarray(c.noise_ar1_joints)
        if not (rest.any() or moving.any()):
            return np.zeros_like(qd)
        e = rng.standard_normal(qd.shape)
        if rho.any():
            e = ar1(e, rho)
        share = np.minimum(np.abs(qd) / MOVING_SPEED, 1.0)
        return (rest + (moving - rest) * share) * e

    def _record(self, traj, payload, run, rate, grid, scenario, temp, q_log, qd_log, i_cmd, qt, qdt, qddt, tn, tff):
        c, spec = self.cfg, self.spec
        rng = np.random.default_rng([self.seed, run, 15485863])
        n_grid = q_log.shape[0]
        clock = c.clock_period is not None
        idx = self._clock(n_grid, grid, rng) if clock else np.arange(n_grid)
        t_grid = np.arange(n_grid) * grid
        i_act = i_cmd
        if c.current_lag:  # the current signal lags the positions
            i_act = np.column_stack([np.interp(t_grid - c.current_lag, t_grid, i_act[:, j]) for j in range(spec.dof)])
        q_log, qd_log, i_act, i_cmd = q_log[idx], qd_log[idx], i_act[idx], i_cmd[idx]
        qt, qdt, qddt, tn, tff = qt[idx], qdt[idx], qddt[idx], tn[idx], tff[idx]
        current = i_act + self._noise(qd_log, rng)
        if c.current_offset:
            current = current + c.current_offset * rng.standard_normal(spec.dof)
        if c.log_decimals is None:
            if c.current_quantum:
                current = np.round(current / c.current_quantum) * c.current_quantum
            if c.encoder_bits:
                qq = 2 * np.pi / 2**c.encoder_bits
                q_log = np.round(q_log / qq) * qq
        t = idx * grid
        if c.timing_jitter and not clock:
            t = t + np.clip(c.timing_jitter * rng.standard_normal(t.size), -0.4 / rate, 0.4 / rate)
        n_log = t.shape[0]
        keep = rng.random(n_log) >= c.drop_rate if c.drop_rate else np.ones(n_log, bool)
        keep[0] = True
        sig = {
            "q": q_log, "qd": qd_log, "current": current, "control_current": i_cmd,
            "q_target": qt, "qd_target": qdt, "qdd_target": qddt,
            "current_target": tff / self.k_control, "torque_target": tn,
        }
        if c.log_decimals is not None:  # a controller that logs a fixed number of decimals
            sig = {k: np.round(v, c.log_decimals) for k, v in sig.items()}
        meta = {
            "robot": spec.name, "sample_rate": 1.0 / c.clock_period if clock else rate,
            "scenario": scenario, "seed": self.seed, "run": run,
            "payload": None if payload is None else {"mass": payload.mass, "com": list(payload.com),
                                                     "inertia": list(payload.inertia)},
            "trajectory": traj.to_dict(), "temperature_c": temp, "twin": c.to_dict(),
            "true_links": [{"mass": l.mass, "com": list(l.com), "inertia": list(l.inertia)} for l in self.true_spec.links],
            "true_torque_per_amp": (self.kt_true * self.eta_motoring).tolist(),
            "control_rate": self.control_rate,
        }
        return Recording(t[keep], {k: v[keep] for k, v in sig.items()}, meta)

    def _current_for(self, tau, qd):
        """Current that produces joint torque tau through the true drive (perfect-tracking mode)."""
        i = tau / (self.kt_true * self.eta_motoring)
        braking = i * qd < 0
        i[braking] = (tau / (self.kt_true * self.eta_braking))[braking]
        return i
