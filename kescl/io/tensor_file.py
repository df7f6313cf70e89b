"""Mitsuba's tensor file: named n-dimensional arrays behind a small header.

The container the RGL format (:mod:`kescl.io.rgl`, formats/rgl.md) is stored
in; it knows nothing of BRDFs. Reads check the header, offsets and sizes
against the file before any field is read.
"""

from __future__ import annotations

import math
import os
import struct
from pathlib import Path

import numpy as np

from kescl.errors import KesclError
from kescl.fileio import atomic_write

MAGIC = b"tensor_file\0"
VERSION = (1, 0)
# Mitsuba's Struct types as its tensor files number them.
DTYPES = {1: np.uint8, 2: np.int8, 3: np.uint16, 4: np.int16, 5: np.uint32, 6: np.int32,
          7: np.uint64, 8: np.int64, 9: np.float16, 10: np.float32, 11: np.float64}
CODES = {np.dtype(t): c for c, t in DTYPES.items()}
MAX_FIELDS = 64
MAX_ELEMENTS = 1 << 28  # per field; an RGL file is tens of MB
MAX_DATA_BYTES = 1 << 27  # all fields together (128 MiB): the reader holds about three times this


def read_tensor_file(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Every field of a tensor file, after checking the header, offsets and sizes against the
    file (sizes in Python integers) before any field is read."""
    path = Path(path)
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(18)
        if len(head) < 18 or head[:12] != MAGIC:
            raise KesclError(f"{path}: not a tensor file (the 'tensor_file' magic is missing).")
        if tuple(head[12:14]) != VERSION:
            raise KesclError(f"{path}: tensor file version {head[12]}.{head[13]} is not 1.0.")
        (n_fields,) = struct.unpack("<I", head[14:18])
        if not 1 <= n_fields <= MAX_FIELDS:
            raise KesclError(f"{path}: the header declares {n_fields} fields; a tensor file kescl "
                             f"reads has 1 to {MAX_FIELDS}.")
        fields, total = {}, 0
        for k in range(n_fields):
            raw = fh.read(2)
            if len(raw) < 2:
                raise KesclError(f"{path}: the field table is truncated (field {k + 1} of {n_fields}).")
            (name_len,) = struct.unpack("<H", raw)
            rest = fh.read(name_len + 11)
            if len(rest) < name_len + 11:
                raise KesclError(f"{path}: the field table is truncated (field {k + 1} of {n_fields}).")
            try:
                name = rest[:name_len].decode("utf-8")
            except UnicodeDecodeError:
                raise KesclError(f"{path}: field {k + 1}'s name is not UTF-8.") from None
            ndim, code, offset = struct.unpack("<HBQ", rest[name_len:])
            raw = fh.read(8 * ndim)
            if len(raw) < 8 * ndim or ndim > 8:
                raise KesclError(f"{path}: field '{name}' has a damaged shape ({ndim} dimensions).")
            shape = tuple(int(n) for n in struct.unpack(f"<{ndim}Q", raw))
            if code not in DTYPES:
                raise KesclError(f"{path}: field '{name}' has unknown type code {code}.")
            count = math.prod(shape)
            nbytes = count * np.dtype(DTYPES[code]).itemsize
            if count > MAX_ELEMENTS or offset + nbytes > size:
                raise KesclError(f"{path}: field '{name}' (shape {shape}) does not fit in the file "
                                 f"({size:,} bytes); it is truncated or damaged.")
            fields[name] = (offset, DTYPES[code], shape)
            total += nbytes
            if total > MAX_DATA_BYTES:
                raise KesclError(f"{path}: the fields hold more than {MAX_DATA_BYTES >> 20} MiB (field "
                                 f"'{name}' has shape {shape}), the most kescl reads from a tensor file; "
                                 "it is damaged or not an RGL material.")
    out = {}
    for name, (offset, dtype, shape) in fields.items():
        out[name] = np.fromfile(path, dtype=np.dtype(dtype).newbyteorder("<"), count=math.prod(shape),
                                offset=offset).reshape(shape)
    return out


def write_tensor_file(path: str | os.PathLike, fields: dict, align: int = 8) -> None:
    """Write named arrays (or str, stored as uint8) as a tensor file, atomically."""
    arrays = {}
    for name, v in fields.items():
        v = np.frombuffer(v.encode("utf-8"), np.uint8) if isinstance(v, str) else np.ascontiguousarray(v)
        if v.dtype not in CODES:
            raise KesclError(f"tensor field '{name}': type {v.dtype} is not storable.")
        arrays[name] = v
    table = bytearray(MAGIC + bytes(VERSION) + struct.pack("<I", len(arrays)))
    entries = []
    for name, v in arrays.items():
        label = name.encode("utf-8")
        table += struct.pack("<H", len(label)) + label + struct.pack("<HB", v.ndim, CODES[v.dtype])
        entries.append(len(table))
        table += struct.pack("<Q", 0) + struct.pack(f"<{v.ndim}Q", *v.shape)
    pos, offsets = len(table), []
    for v in arrays.values():
        pos = -(-pos // align) * align
        offsets.append(pos)
        pos += v.nbytes
    for at, off in zip(entries, offsets):
        table[at:at + 8] = struct.pack("<Q", off)
    with atomic_write(path, "wb") as fh:
        fh.write(table)
        for off, v in zip(offsets, arrays.values()):
            fh.write(b"\0" * (off - fh.tell()))
            fh.write(v.astype(v.dtype.newbyteorder("<"), copy=False).tobytes())
