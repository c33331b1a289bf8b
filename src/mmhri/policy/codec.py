"""msgpack with numpy arrays, byte-compatible with openpi's `openpi_client.msgpack_numpy`.

openpi encodes an array as the map {b"__ndarray__": True, b"data": raw bytes, b"dtype":
dtype.str, b"shape": shape} and a numpy scalar as {b"__npgeneric__": True, b"data": item,
b"dtype": dtype.str}; object, void and complex arrays are refused (no pickle, ever). Written
here rather than imported because openpi-client pins numpy < 2, which the rest of mmHRI does not.
"""

from __future__ import annotations

import msgpack
import numpy as np


def _encode(obj):
    if isinstance(obj, (np.ndarray, np.generic)) and obj.dtype.kind in "VOc":
        raise TypeError(
            f"cannot send arrays of dtype {obj.dtype} (object, void and complex are not part of the protocol)"
        )
    if isinstance(obj, np.ndarray):
        return {
            b"__ndarray__": True,
            b"data": np.ascontiguousarray(obj).tobytes(),
            b"dtype": obj.dtype.str,
            b"shape": obj.shape,
        }
    if isinstance(obj, np.generic):
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    raise TypeError(f"cannot send {type(obj).__name__}")


def _decode(obj: dict):
    if b"__ndarray__" in obj:
        dtype = np.dtype(obj[b"dtype"])
        if dtype.kind in "VOc":
            raise ValueError(f"refusing array of dtype {dtype}")
        return np.ndarray(buffer=obj[b"data"], dtype=dtype, shape=obj[b"shape"])
    if b"__npgeneric__" in obj:
        return np.dtype(obj[b"dtype"]).type(obj[b"data"])
    return obj


def packb(obj) -> bytes:
    data = msgpack.packb(obj, default=_encode)
    assert isinstance(data, bytes)  # packb without a stream returns the bytes
    return data


def unpackb(data: bytes):
    return msgpack.unpackb(data, object_hook=_decode)
