"""Arrays in the database: ``.npy`` bytes, loaded without pickle and checked for dtype and shape."""

from __future__ import annotations

import io

import numpy as np


class ArrayError(ValueError):
    """Stored bytes that are not the array they should be (corrupt row, or wrong column)."""

    code = "corrupt_array"


def to_npy(array: np.ndarray) -> bytes:
    """Serialise a numeric array to ``.npy`` bytes (object arrays are refused)."""
    array = np.ascontiguousarray(array)
    if array.dtype.hasobject:
        raise ArrayError("object arrays cannot be stored")
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=False)
    return buffer.getvalue()


def from_npy(data: bytes, kind: str, shape: tuple[int | None, ...]) -> np.ndarray:
    """Load ``.npy`` bytes, checking the dtype kind ("f" float, "i" int, "b" bool, "u" unsigned) and
    the shape (``None`` = any length on that axis)."""
    try:
        array = np.load(io.BytesIO(data), allow_pickle=False)
    except Exception as exc:  # numpy raises several types for bad headers
        raise ArrayError(f"stored array is unreadable: {exc}") from exc
    if array.dtype.kind != kind:
        raise ArrayError(f"stored array has dtype {array.dtype}, expected kind {kind!r}")
    if array.ndim != len(shape) or any(s not in (None, a) for s, a in zip(shape, array.shape, strict=True)):
        raise ArrayError(f"stored array has shape {array.shape}, expected {shape}")
    return array
