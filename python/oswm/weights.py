"""oswm's weight format from Python: safetensors files with ``oswm.*`` metadata.

The engine defines the format (tensor names and shapes per configuration, the metadata
keys, the version); :func:`tensor_layout` and :func:`metadata` ask it, so a writer in
Python (the PyTorch trainer's exporter) cannot drift from the loader. :func:`save`
writes a file atomically; :func:`read` reads any safetensors file of f32/f16 tensors.
"""

from __future__ import annotations

import json
import os
import struct
import tempfile
import zlib
from typing import Dict, List, Tuple, Union

import numpy as np

from . import _native

__all__ = ["config_metadata", "metadata", "tensor_layout", "save", "read", "parse"]

_DTYPES = {"F32": np.dtype("<f4"), "F16": np.dtype("<f2"), "I8": np.dtype("i1")}


def config_metadata(config: dict) -> Dict[str, str]:
    """``oswm.*`` metadata entries of a configuration dict shaped like
    :attr:`oswm.Model.config` (nested ``encoder``/``decoder`` dicts)."""
    def text(v) -> str:
        return str(v).lower() if isinstance(v, bool) else str(v)

    meta = {"oswm.format_version": str(_native.FORMAT_VERSION)}
    for key, value in config.items():
        if isinstance(value, dict):
            for k, v in value.items():
                meta[f"oswm.{key}_{k}"] = text(v)
        else:
            meta[f"oswm.{key}"] = text(value)
    return meta


def metadata(config: dict) -> Dict[str, str]:
    """The metadata a weight file of ``config`` carries, validated by the engine."""
    return dict(_native.model_metadata(config_metadata(config)))


def tensor_layout(config: dict) -> List[Tuple[str, Tuple[int, ...]]]:
    """Every tensor of the format for ``config``, in order, with its PyTorch shape."""
    return [(name, tuple(shape)) for name, shape in _native.tensor_layout(config_metadata(config))]


def save(path: Union[str, os.PathLike], tensors: Dict[str, np.ndarray], meta: Dict[str, str]) -> None:
    """Writes ``tensors`` (float32) and ``meta`` as a safetensors file: to a temporary file
    beside ``path``, then renamed over it, so a failed write leaves ``path`` as it was. The
    metadata gains ``oswm.checksum``, the CRC-32 of the tensors' bytes, which the engine
    checks when it loads the file."""
    header: dict = {"__metadata__": dict(meta)}
    blobs, offset = [], 0
    for name, value in tensors.items():
        arr = np.ascontiguousarray(value, dtype="<f4")
        blob = arr.tobytes()
        header[name] = {"dtype": "F32", "shape": list(arr.shape), "data_offsets": [offset, offset + len(blob)]}
        blobs.append(blob)
        offset += len(blob)
    crc = 0
    for blob in blobs:
        crc = zlib.crc32(blob, crc)
    header["__metadata__"]["oswm.checksum"] = f"crc32:{crc & 0xFFFFFFFF:08x}"
    head = json.dumps(header, separators=(",", ":")).encode()
    head += b" " * (-len(head) % 8)
    path = os.fspath(path)
    fd, tmp = tempfile.mkstemp(prefix=os.path.basename(path) + ".tmp", dir=os.path.dirname(path) or ".")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(struct.pack("<Q", len(head)))
            f.write(head)
            for blob in blobs:
                f.write(blob)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def read(path: Union[str, os.PathLike]) -> Tuple[Dict[str, np.ndarray], Dict[str, str]]:
    """The tensors (as float32 arrays) and metadata of a safetensors file."""
    with open(path, "rb") as f:
        data = f.read()
    try:
        return parse(data)
    except ValueError as e:
        raise ValueError(f"{os.fspath(path)}: {e}") from None


def parse(data: bytes) -> Tuple[Dict[str, np.ndarray], Dict[str, str]]:
    """The tensors (as float32 arrays) and metadata of a safetensors file's bytes."""
    if len(data) < 8:
        raise ValueError("not a safetensors file (shorter than 8 bytes)")
    (n,) = struct.unpack("<Q", data[:8])
    if n > len(data) - 8:
        raise ValueError(f"header length {n} exceeds the file")
    header = json.loads(data[8 : 8 + n])
    meta = header.pop("__metadata__", {}) or {}
    body = memoryview(data)[8 + n :]
    tensors = {}
    int8 = []
    for name, spec in header.items():
        dtype = _DTYPES.get(spec["dtype"])
        if dtype is None:
            raise ValueError(f"tensor {name}: unsupported dtype {spec['dtype']}")
        start, end = spec["data_offsets"]
        arr = np.frombuffer(body[start:end], dtype=dtype).reshape(spec["shape"])
        tensors[name] = arr.astype(np.float32)
        if spec["dtype"] == "I8":
            int8.append(name)
    # Int8 matrices (format version 3) come back dequantised: value * the row's scale.
    for name in int8:
        scales = tensors.pop(f"{name}_scale", None)
        if scales is None or scales.shape != (tensors[name].shape[0],):
            raise ValueError(f"int8 tensor {name}: scales {name}_scale missing or misshapen")
        tensors[name] = tensors[name] * scales[:, None]
    return tensors, meta
