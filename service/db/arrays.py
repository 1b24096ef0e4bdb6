"""Arrays in the database: zlib-compressed bytes with dtype, shape, units and a SHA-256 checksum
of the raw bytes, verified on every read."""

from __future__ import annotations

import hashlib
import uuid
import zlib

import numpy as np
import numpy.typing as npt
from sqlalchemy.orm import Session

from service.db.models import ArrayBlob

#: zlib level: 6 is zlib's default balance; per-tooth histories compress about 2:1.
COMPRESSION_LEVEL = 6


class ArrayChecksumError(RuntimeError):
    """A stored array's bytes no longer match the checksum written with them."""


def store_array(session: Session, array: npt.ArrayLike, units: str = "") -> ArrayBlob:
    """Add a compressed copy of ``array`` (C order, little-endian) to the session; flushes."""
    a = np.ascontiguousarray(array)
    if a.dtype.byteorder == ">":
        a = a.astype(a.dtype.newbyteorder("<"))
    raw = a.tobytes()
    blob = ArrayBlob(id=uuid.uuid4(), sha256=hashlib.sha256(raw).hexdigest(), dtype=a.dtype.str,
                     shape=list(a.shape), units=units, codec="zlib", nbytes=len(raw),
                     data=zlib.compress(raw, COMPRESSION_LEVEL))
    session.add(blob)
    session.flush()
    return blob


def load_array(blob: ArrayBlob) -> npt.NDArray[np.generic]:
    """The array of ``blob``; raises :class:`ArrayChecksumError` if its bytes were altered."""
    if blob.codec != "zlib":
        raise ArrayChecksumError(f"array {blob.id}: unknown codec {blob.codec!r}")
    raw = zlib.decompress(blob.data)
    if len(raw) != blob.nbytes or hashlib.sha256(raw).hexdigest() != blob.sha256:
        raise ArrayChecksumError(f"array {blob.id}: checksum mismatch, stored bytes are corrupt")
    out: npt.NDArray[np.generic] = np.frombuffer(raw, dtype=np.dtype(blob.dtype)).reshape(
        blob.shape)
    return out
