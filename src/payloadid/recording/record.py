"""The Recording: per-sample time and, per joint, the nine signals a UR controller gives.

Stored as Parquet with the metadata (robot, rate, payload truth, trajectory, scenario,
seed, temperatures, schema version) as JSON in the file's schema metadata.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from payloadid.errors import PayloadIDError

SCHEMA_VERSION = 1

# Seed 2: the nine process quantities a UR controller gives per joint.
SIGNALS = (
    "q",  # actual position, rad
    "qd",  # actual velocity, rad/s
    "current",  # actual motor current, A
    "control_current",  # current commanded by the joint controller, A
    "q_target",  # rad
    "qd_target",  # rad/s
    "qdd_target",  # rad/s^2
    "current_target",  # A, the controller's model-based current
    "torque_target",  # N.m, the controller's model-based torque
)


@dataclass
class Recording:
    t: np.ndarray  # (N,) s, strictly increasing
    signals: dict[str, np.ndarray]  # name -> (N, nv)
    meta: dict = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)  # what the reader reported and skipped

    def __post_init__(self):
        self.t = np.asarray(self.t, float)
        n = self.t.shape[0]
        for k, v in list(self.signals.items()):
            if k not in SIGNALS:
                raise PayloadIDError(f"recording signal {k!r} is not one of {', '.join(SIGNALS)}.")
            v = np.asarray(v, float)
            if v.ndim != 2 or v.shape[0] != n:
                raise PayloadIDError(f"recording signal {k!r} has shape {v.shape}; expected ({n}, joints).")
            self.signals[k] = v
        self.meta.setdefault("schema_version", SCHEMA_VERSION)

    @property
    def n_samples(self) -> int:
        return self.t.shape[0]

    @property
    def dof(self) -> int:
        return next(iter(self.signals.values())).shape[1]

    @property
    def missing(self) -> list[str]:
        return [s for s in SIGNALS if s not in self.signals]

    @property
    def rate(self) -> float:
        return float(1.0 / np.median(np.diff(self.t))) if self.n_samples > 1 else float("nan")

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self.signals:
            src = self.meta.get("source", "this recording")
            raise PayloadIDError(f"{src} has no {name!r} signal (it has: {', '.join(self.signals)}).")
        return self.signals[name]

    def equals(self, other: "Recording", atol: float = 0.0) -> bool:
        if set(self.signals) != set(other.signals) or self.n_samples != other.n_samples:
            return False
        same = np.allclose(self.t, other.t, atol=atol, rtol=0)
        return same and all(np.allclose(self.signals[k], other.signals[k], atol=atol, rtol=0) for k in self.signals)

    # ---- Parquet ------------------------------------------------------------------
    def to_table(self):
        import pyarrow as pa

        cols = {"t": self.t}
        for k, v in self.signals.items():
            for j in range(v.shape[1]):
                cols[f"{k}_{j}"] = v[:, j]
        table = pa.table(cols)
        return table.replace_schema_metadata({b"payloadid": json.dumps(self.meta).encode()})

    def write_parquet(self, path) -> None:
        import pyarrow.parquet as pq

        pq.write_table(self.to_table(), str(path), compression="zstd")

    @classmethod
    def from_table(cls, table, source: str = "table") -> "Recording":
        meta_raw = (table.schema.metadata or {}).get(b"payloadid")
        if meta_raw is None:
            raise PayloadIDError(f"{source} is a Parquet file without payloadid metadata; read it with --format generic.")
        meta = json.loads(meta_raw)
        if meta.get("schema_version", 0) > SCHEMA_VERSION:
            raise PayloadIDError(f"{source} has schema version {meta['schema_version']}; this payloadid reads up to {SCHEMA_VERSION}.")
        names = table.column_names
        sig = {}
        for k in SIGNALS:
            js = sorted(int(c[len(k) + 1:]) for c in names if c.startswith(k + "_") and c[len(k) + 1:].isdigit())
            if js:
                sig[k] = np.column_stack([table.column(f"{k}_{j}").to_numpy() for j in js])
        meta["source"] = source
        return cls(table.column("t").to_numpy(), sig, meta)
