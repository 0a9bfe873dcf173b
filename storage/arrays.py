"""Compact array storage: one ``.npy`` byte string per array (dtype and shape kept)."""

from __future__ import annotations

import io

import numpy as np


def to_bytes(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(array), allow_pickle=False)
    return buf.getvalue()


def from_bytes(data: bytes) -> np.ndarray:
    return np.load(io.BytesIO(data), allow_pickle=False)
