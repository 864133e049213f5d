"""A dataset: a folder of Parquet recordings and an index.parquet to filter them."""

from __future__ import annotations

import json
from pathlib import Path

from payloadid.errors import PayloadIDError
from payloadid.recording.record import Recording

INDEX = "index.parquet"


def index_row(name: str, rec: Recording) -> dict:
    pl = rec.meta.get("payload") or {}
    com = pl.get("com", [None] * 3)
    return {
        "file": name, "robot": rec.meta.get("robot"), "scenario": rec.meta.get("scenario"),
        "mass": pl.get("mass"), "com_x": com[0], "com_y": com[1], "com_z": com[2],
        "seed": rec.meta.get("seed"), "run": rec.meta.get("run"), "n_samples": rec.n_samples,
        "rate": rec.meta.get("sample_rate"),
    }


def write_index(folder, rows: list[dict], meta: dict | None = None) -> Path:
    import pyarrow as pa
    import pyarrow.parquet as pq

    folder = Path(folder)
    table = pa.Table.from_pylist(sorted(rows, key=lambda r: r["file"]))
    table = table.replace_schema_metadata({b"payloadid_dataset": json.dumps(meta or {}).encode()})
    pq.write_table(table, str(folder / INDEX))
    return folder / INDEX


class Dataset:
    def __init__(self, folder):
        self.folder = Path(folder)
        p = self.folder / INDEX
        if not p.is_file():
            raise PayloadIDError(f"{self.folder} is not a payloadid dataset (no {INDEX}).")
        import pyarrow.parquet as pq

        t = pq.read_table(str(p))
        self.meta = json.loads((t.schema.metadata or {}).get(b"payloadid_dataset", b"{}"))
        self.index = t.to_pandas()

    def __len__(self) -> int:
        return len(self.index)

    def filter(self, **eq):
        df = self.index
        for k, v in eq.items():
            if k not in df.columns:
                raise PayloadIDError(f"dataset index has no column {k!r}; columns: {', '.join(df.columns)}.")
            df = df[df[k] == v]
        return df

    def load(self, file: str) -> Recording:
        from payloadid.recording.readers import read_recording

        return read_recording(self.folder / file, format="payloadid")
