"""A run's raw samples as one compressed ``.npz`` file, with its SHA-256 for the run record."""

from __future__ import annotations

import hashlib
import io
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from turncal.service.station.streams import SlotStream


def write_raw(path: Path, streams: Mapping[int, SlotStream]) -> str:
    """Write every slot's samples (arrays ``slot<N>/<name>``) to ``path``; the file's SHA-256."""
    arrays = {}
    for slot, stream in streams.items():
        for name, values in stream.concatenated().items():
            arrays[f"slot{slot}/{name}"] = values
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)  # type: ignore[arg-type]
    data = buffer.getvalue()
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return hashlib.sha256(data).hexdigest()
