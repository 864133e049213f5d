"""Recordings: the nine-signal format, Parquet storage, datasets, and readers for robot logs."""

from payloadid.recording.dataset import Dataset, index_row, write_index
from payloadid.recording.readers import FORMATS, describe, detect_format, read_recording, write_rtde_csv
from payloadid.recording.record import SCHEMA_VERSION, SIGNALS, Recording

__all__ = [
    "FORMATS", "SCHEMA_VERSION", "SIGNALS", "Dataset", "Recording", "describe", "detect_format", "index_row",
    "read_recording", "write_index", "write_rtde_csv",
]
