"""Named data-generation protocols (the seeds' experiments) and a parallel runner.

Default sizes are small enough to run here; `full=True` gives the seeds' sizes.
"""

from __future__ import annotations

import json
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from payloadid.errors import PayloadIDError
from payloadid.sim.config import TwinConfig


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
    ]
}


def protocol_runs(proto: Protocol, full: bool = False) -> list[dict]:
    from payloadid.robots import get_robot

    reps = proto.full_repetitions if full else proto.repetitions
    runs = []
    for robot in proto.robots:
        loads = proto.loads or _steps(get_robot(robot).rated_payload, 0.5)
        for load in loads:
            for r in range(reps):
                runs.append({"robot": robot, "mass": load, "rep": r})
    return runs


def _worker(args):
    from payloadid.excitation.fourier import FourierTrajectory
    from payloadid.recording.dataset import index_row
    from payloadid.robots import get_robot
    from payloadid.sim.twin import Twin, payload_link

    job, traj_d, cfg_d, seed, out, proto_d = args
    spec = get_robot(job["robot"])
    twin = Twin(spec, TwinConfig(**cfg_d), seed=seed)
    traj = FourierTrajectory.from_dict(traj_d)
    payload = payload_link(job["mass"], proto_d["com"]) if job["mass"] > 0 else None
    rec = twin.run(traj, payload, run=job["run"], rate=proto_d["rate"], scenario=proto_d["name"])
    name = f"{job['robot']}_m{job['mass']:07.3f}_r{job['rep']:03d}.parquet"
    rec.write_parquet(Path(out) / name)
    return index_row(name, rec)


def simulate(proto: Protocol, out, seed: int = 0, cfg: TwinConfig | None = None, full: bool = False,
             workers: int | None = None, progress=None, limit: int | None = None) -> list[dict]:
    """Run every recording of the protocol into folder out (Parquet + index.parquet)."""
    from payloadid.dynamics.model import Dynamics
    from payloadid.excitation.design import ExcitationConfig, design_excitation
    from payloadid.recording.dataset import write_index
    from payloadid.robots import get_robot

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = cfg or TwinConfig()
    runs = protocol_runs(proto, full)[:limit]
    trajs = {}
    for robot in proto.robots:
        ecfg = ExcitationConfig(duration=proto.duration, maxiter=60, seed=seed)
        trajs[robot] = design_excitation(Dynamics(get_robot(robot)), ecfg).trajectory.to_dict()
    # Runs of one robot are numbered in time order so joints warm up across the dataset.
    counters: dict[str, int] = {}
    jobs = []
    for j in runs:
        j = dict(j, run=counters.get(j["robot"], 0))
        counters[j["robot"]] = j["run"] + 1
        jobs.append((j, trajs[j["robot"]], cfg.to_dict(), seed, str(out), asdict(proto)))
    rows = []
    workers = workers or os.cpu_count() or 1
    if workers == 1:
        for a in jobs:
            rows.append(_worker(a))
            if progress:
                progress()
    else:
        with ProcessPoolExecutor(workers) as ex:
            for row in ex.map(_worker, jobs):
                rows.append(row)
                if progress:
                    progress()
    write_index(out, rows, {"protocol": proto.name, "seed": seed, "full": full, "twin": cfg.to_dict()})
    return rows


def load_config(path) -> TwinConfig:
    p = Path(path)
    try:
        d = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise PayloadIDError(f"{p}: not a readable JSON twin configuration ({e}).") from None
    known = set(TwinConfig.__dataclass_fields__)
    bad = set(d) - known
    if bad:
        raise PayloadIDError(f"{p}: unknown twin settings {', '.join(sorted(bad))}.")
    return TwinConfig(**d)
