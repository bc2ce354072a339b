"""JSON files of a run and of its post-processing (results.json, postprocess.json), written
atomically; numpy arrays and scalars as JSON lists and numbers. No dolfinx: the post-processing
uses it too."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np


def write_json_atomic(path: Path, data: dict) -> None:
    """Write JSON to ``path`` via a temporary file and ``os.replace`` (never half-written)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w") as fh:
        json.dump(data, fh, indent=1, default=json_default)
        fh.write("\n")
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def json_default(o):
    """``default`` of :func:`json.dump`: numpy arrays as lists, numpy scalars as numbers."""
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
