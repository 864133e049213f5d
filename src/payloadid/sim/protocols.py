"""Named data-generation protocols (the seeds' experiments) and a parallel runner.

Default sizes are small enough to run here; `full=True` gives the seeds' sizes.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from payloadid.errors import PayloadIDError
from payloadid.excitation.design import ExcitationConfig, design_excitation, design_key
from payloadid.executors import LocalExecutor
from payloadid.robots import get_robot, robot_names
from payloadid.sim.config import TwinConfig
from payloadid.sim.scenarios import Scenario
from payloadid.sim.twin import arm_spec

BATCH = 8  # runs stepped in lockstep per process (fixed, so results do not depend on the core count)


@dataclass(frozen=True)
class Protocol:
    name: str
    robots: tuple[str, ...]
    loads: tuple[float, ...]  # kg
    repetitions: int
    full_repetitions: int
    duration: float  # s
    rate: float | None = None  # Hz; None: the robot's own
    com: tuple[float, float, float] = (0.0, 0.0, 0.05)  # payload COM, flange frame
    description: str = ""
    scenarios: tuple[Scenario, ...] = (Scenario(),)

    def __post_init__(self):
        if self.repetitions < 1 or not self.robots:  # empty loads: 0.5 kg steps to the rated payload
            raise PayloadIDError(f"protocol {self.name}: needs robots, loads and at least one repetition.")


def _steps(top: float, step: float) -> tuple[float, ...]:
    return tuple(float(x) for x in np.round(np.arange(0.0, top + 1e-9, step), 4))


PROTOCOLS: dict[str, Protocol] = {
    p.name: p
    for p in [
        Protocol("seed2-ur5", ("ur5",), _steps(4.0, 0.5), 2, 50, 19.2, 125.0,
                 description="Seed 2: UR5, loads 0-4 kg at 0.5 kg, 50 repetitions, 2400 samples at 125 Hz."),
        Protocol("seed2-ur5-unseen", ("ur5",), _steps(4.0, 0.05), 1, 1, 19.2, 125.0,
                 description="Seed 2: 81 unseen loads 0-4 kg at 0.05 kg."),
        Protocol("seed1-qh165", ("efort_qh165",), _steps(4.0, 0.5), 2, 50, 20.0, 120.0,
                 description="Seed 1 Table 2: EFORT QH165, 120 Hz, 20 s cycles, loads 0-4 kg at 0.5 kg."),
        Protocol("seed1-multirobot", ("kuka_kr20", "fanuc_lrmate200id", "yaskawa_gp7"), (), 1, 10, 20.0,
                 description="Seed 1 Table 5: KR20, LR Mate 200iD, GP7 at 0.5 kg steps up to the rated payload."),
        Protocol("seed1-dynamic", ("kuka_kr20",), _steps(20.0, 5.0), 2, 10, 20.0, com=(0.0, 0.0, 0.1),
                 description="Seed 1 Table 6 on the KR20: picking, welding and polishing scenarios, loads 0-20 kg.",
                 scenarios=(
                     Scenario("picking", accel_g=(0.5, 0.5), com_offset=0.03,
                              description="workpiece picking: COM offset +-30 mm, 0.5 g"),
                     Scenario("welding", accel_g=(0.3, 0.6),
                              description="welding path: peak acceleration 0.3-0.6 g, drawn per repetition"),
                     Scenario("polishing", accel_g=(0.4, 0.4), load_fluctuation=2.0, fluctuation_hz=1.0,
                              reciprocating=True,
                              description="polishing: reciprocating stroke at 0.4 g, contact load fluctuating "
                                          "+-2 kg at 1 Hz"),
                 )),
    ]
}


def protocol_runs(proto: Protocol, full: bool = False) -> list[dict]:
    reps = proto.full_repetitions if full else proto.repetitions
    runs = []
    for robot in proto.robots:
        loads = proto.loads or _steps(get_robot(robot).rated_payload, 0.5)
        for si, sc in enumerate(proto.scenarios):
            for li, load in enumerate(loads):
                for r in range(reps):
                    runs.append({"robot": robot, "mass": load, "rep": r, "scenario": si, "load_index": li})
    return runs


def _job_settings(proto: Protocol, job: dict, seed: int) -> dict:
    """Per-recording draws of a scenario: trajectory key, acceleration, COM offset, force phase."""
    sc = proto.scenarios[job["scenario"]]
    rng_rep = np.random.default_rng([seed, job["scenario"], job["rep"], 4099])
    accel = None if sc.accel_g is None else float(rng_rep.uniform(*sc.accel_g))
    rng = np.random.default_rng([seed, job["scenario"], job["rep"], job["load_index"], 31337])
    off = rng.uniform(-sc.com_offset, sc.com_offset, 2) if sc.com_offset else np.zeros(2)
    com = (proto.com[0] + off[0], proto.com[1] + off[1], proto.com[2])
    phase = float(rng.uniform(0, 2 * np.pi))
    # one trajectory per (robot, scenario, repetition) when the acceleration varies, else per robot
    key = (job["robot"], job["scenario"], job["rep"] if sc.accel_g and sc.accel_g[0] != sc.accel_g[1] else -1)
    return {"accel_g": accel, "com": com, "phase": phase, "key": key}


def _worker(args):
    from payloadid.excitation.fourier import FourierTrajectory
    from payloadid.recording.dataset import index_row
    from payloadid.sim.scenarios import contact_force
    from payloadid.sim.twin import Twin, payload_link

    jobs, traj_d, cfg_d, seed, out, proto = args
    spec = get_robot(jobs[0]["robot"])
    twin = Twin(spec, TwinConfig(**cfg_d), seed=seed)
    traj = FourierTrajectory.from_dict(traj_d)
    payloads, forces, names, scen = [], [], [], []
    for job in jobs:
        sc = proto.scenarios[job["scenario"]]
        payloads.append(payload_link(job["mass"], job["com"]) if job["mass"] > 0 else None)
        forces.append(contact_force(sc.load_fluctuation, sc.fluctuation_hz, job["phase"])
                      if sc.load_fluctuation else None)
        tag = "" if len(proto.scenarios) == 1 else f"{sc.name}_"
        names.append(f"{job['robot']}_{tag}m{job['mass']:07.3f}_r{job['rep']:03d}.parquet")
        scen.append(proto.name if len(proto.scenarios) == 1 else f"{proto.name}/{sc.name}")
    recs = twin.run_batch(traj, payloads, [j["run"] for j in jobs], rate=proto.rate, scenario=scen[0],
                          flange_forces=forces if any(f is not None for f in forces) else None)
    rows = []
    for job, rec, name in zip(jobs, recs, names):
        sc = proto.scenarios[job["scenario"]]
        rec.meta["scenario_settings"] = {"name": sc.name, "peak_accel_g": job["accel_g"],
                                         "reciprocating": sc.reciprocating,
                                         "load_fluctuation_kg": sc.load_fluctuation, "force_phase": job["phase"]}
        rec.write_parquet(Path(out) / name)
        rows.append(index_row(name, rec))
    return rows


def run_batches(worker, batches: list, workers: int | None, progress=None, executor=None) -> list[dict]:
    """Index rows of every batch (a batch's first item: its jobs), in order, on local processes
    or on `executor` (payloadid.executors: local or Ray)."""
    rows = []
    for part in (executor or LocalExecutor(workers)).map(worker, batches):
        rows.extend(part)
        if progress:
            progress(len(part))
    return rows


_DESIGNED: dict[tuple, tuple] = {}  # (robot, excitation config) -> (trajectory, where it came from), this process
STORED_SEEDS = (0, 1, 2, 3)  # the seeds whose protocol designs are stored


def design_config(duration: float, seed: int = 0, reciprocating: bool = False, maxiter: int = 60,
                  workspace=None) -> ExcitationConfig:
    """The excitation settings a protocol's runs are designed with."""
    return ExcitationConfig(duration=duration, maxiter=maxiter, seed=seed, reciprocating=reciprocating,
                            **({} if workspace is None else {"workspace": workspace}))


def stored_design_configs() -> list[tuple[str, ExcitationConfig]]:
    """(robot, settings) of every design the store keeps: each protocol's settings on every
    catalog robot at every protocol's duration, seeds STORED_SEEDS, both path forms (the
    mismatch suite's and the transfer benchmarks' are among them); and `excite`'s defaults."""
    durations = sorted({p.duration for p in PROTOCOLS.values()})
    forms = sorted({sc.reciprocating for p in PROTOCOLS.values() for sc in p.scenarios})
    out = []
    for robot in robot_names():
        out += [(robot, design_config(d, s, r)) for d in durations for s in STORED_SEEDS for r in forms]
        out.append((robot, ExcitationConfig()))
    return out


def simulate(proto: Protocol, out, seed: int = 0, cfg: TwinConfig | None = None, full: bool = False,
             workers: int | None = None, progress=None, limit: int | None = None, workspace=None,
             executor=None, design_maxiter: int = 60) -> list[dict]:
    """Run every recording of the protocol into folder out (Parquet + index.parquet).
    workspace: where the excitations may take the arm (default: above the base plane);
    executor: where the batches run (default: local processes); design_maxiter: the
    excitation optimiser's iterations (fewer: a quicker, less well conditioned design)."""
    from payloadid.dynamics.model import Dynamics
    from payloadid.recording.dataset import write_index
    from payloadid.sim.scenarios import scale_to_peak_acceleration

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = cfg or TwinConfig()
    runs = protocol_runs(proto, full)[:limit]
    designed, excitations = {}, []
    for robot in proto.robots:
        for recip in sorted({sc.reciprocating for sc in proto.scenarios}):
            ecfg = design_config(proto.duration, seed, recip, design_maxiter, workspace)
            key = (robot, repr(ecfg))
            if key not in _DESIGNED:  # the design is the slow part of a small dataset
                dyn = Dynamics(get_robot(robot))
                res = design_excitation(dyn, ecfg)
                _DESIGNED[key] = (res.trajectory, {"robot": robot, "reciprocating": recip,
                                                   "design_key": design_key(dyn, ecfg), "stored": res.stored})
            designed[robot, recip] = _DESIGNED[key][0]
            excitations.append(_DESIGNED[key][1])
    # Runs of one robot are numbered in time order so joints warm up across the dataset.
    counters: dict[str, int] = {}
    groups: dict[tuple, list] = {}
    trajs: dict[tuple, dict] = {}
    for j in runs:
        j = dict(j, run=counters.get(j["robot"], 0), **_job_settings(proto, j, seed))
        counters[j["robot"]] = j["run"] + 1
        key = j.pop("key")
        if key not in trajs:
            base = designed[j["robot"], proto.scenarios[j["scenario"]].reciprocating]
            tr = base if j["accel_g"] is None else scale_to_peak_acceleration(get_robot(j["robot"]), base, j["accel_g"])
            trajs[key] = tr.to_dict()
        groups.setdefault(key, []).append(j)
    batches = []
    for key, jobs in groups.items():
        for k in range(0, len(jobs), BATCH):
            batches.append((jobs[k:k + BATCH], trajs[key], cfg.to_dict(), seed, str(out), proto))
    rows = run_batches(_worker, batches, workers, progress, executor)
    write_index(out, rows, {"protocol": proto.name, "seed": seed, "full": full, "twin": cfg.to_dict(),
                            "excitations": excitations})
    return rows


def read_twin(path) -> tuple[str | None, TwinConfig, dict]:
    """A twin file: TwinConfig fields as JSON, or what payloadid fit-twin writes (robot, config,
    report). Returns (robot or None, config, report)."""
    p = Path(path)
    try:
        d = json.loads(p.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise PayloadIDError(f"{p}: not a readable JSON twin configuration ({e}).") from None
    if not isinstance(d, dict):
        raise PayloadIDError(f"{p}: a twin configuration is a JSON object of settings.")
    robot, report = None, {}
    if d.get("kind") == "payloadid twin":
        robot, report, d = d.get("robot"), d.get("report", {}), d.get("config", {})
    try:
        cfg = TwinConfig.from_settings(d)
        if robot is not None:  # a fitted twin names its robot: its per-joint settings and links must fit it
            spec = get_robot(robot)
            cfg.per_joint(spec.dof)
            arm_spec(spec, cfg)
    except TypeError as e:
        raise PayloadIDError(f"{p}: {e}.") from None
    except PayloadIDError as e:
        raise PayloadIDError(f"{p}: {e}") from None
    return robot, cfg, report


def load_config(path) -> TwinConfig:
    return read_twin(path)[1]


def _replay_worker(args):
    from payloadid.recording.dataset import index_row
    from payloadid.sim.replay import SplineTrajectory
    from payloadid.sim.twin import Twin, payload_link

    jobs, robot, traj_d, cfg_d, seed, out, rate = args
    twin = Twin(get_robot(robot), TwinConfig(**cfg_d), seed=seed)
    traj = SplineTrajectory.from_dict(traj_d)
    payloads = [payload_link(j["mass"], j["com"]) if j["mass"] > 0 else None for j in jobs]
    recs = twin.run_batch(traj, payloads, [j["run"] for j in jobs], rate=rate, scenario="replay")
    rows = []
    for j, rec in zip(jobs, recs):
        name = f"{robot}_replay_m{j['mass']:07.3f}_r{j['rep']:03d}.parquet"
        rec.write_parquet(Path(out) / name)
        rows.append(index_row(name, rec))
    return rows


def simulate_replay(robot: str, traj, masses, repetitions: int, out, seed: int = 0, cfg: TwinConfig | None = None,
                    rate: float | None = None, com=(0.0, 0.0, 0.05), workers: int | None = None,
                    progress=None, executor=None, com_spread: float = 0.0) -> list[dict]:
    """A dataset of one trajectory (e.g. fitted to a real run) carrying each mass `repetitions`
    times, runs numbered in time order; Parquet + index.parquet in folder out. com_spread (m):
    each run's centre of mass drawn uniformly in a ball of this radius around com, from the
    seed, a point behind the flange moved onto its plane (z = 0): an unknown tool's COM is
    not the training set's one."""
    from payloadid.recording.dataset import write_index

    if not (np.isfinite(com_spread) and com_spread >= 0):
        raise PayloadIDError(f"com_spread must be a distance >= 0 m, got {com_spread}.")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = cfg or TwinConfig()
    jobs = [{"mass": float(m), "rep": r, "com": tuple(com)} for r in range(repetitions) for m in masses]
    if com_spread > 0:
        rng = np.random.default_rng([seed, 7919])
        for j in jobs:
            d = rng.normal(size=3)
            c = np.asarray(com, float) + com_spread * rng.uniform() ** (1 / 3) * d / np.linalg.norm(d)
            j["com"] = (float(c[0]), float(c[1]), float(max(c[2], 0.0)))
    for k, j in enumerate(jobs):
        j["run"] = k
    batches = [(jobs[k:k + BATCH], robot, traj.to_dict(), cfg.to_dict(), seed, str(out), rate)
               for k in range(0, len(jobs), BATCH)]
    rows = run_batches(_replay_worker, batches, workers, progress, executor)
    write_index(out, rows, {"protocol": "replay", "seed": seed, "twin": cfg.to_dict(), "trajectory": "spline"})
    return rows
