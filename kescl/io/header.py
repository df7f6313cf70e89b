"""The checks every binary table reader makes on its header (magic bytes, int32 words) and file size."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Callable

import numpy as np

from kescl.errors import KesclError


def starts_with(path: Path, magic: bytes) -> bool:
    """Whether the file begins with ``magic`` (a sniffer's test; never raises)."""
    try:
        with open(path, "rb") as fh:
            return fh.read(len(magic)) == magic
    except OSError:
        return False


def header_words(path: Path, n_words: int) -> list[int] | None:
    """The first ``n_words`` little-endian int32 words as Python ints, or None if too short."""
    try:
        with open(path, "rb") as fh:
            raw = fh.read(4 * n_words)
    except OSError:
        return None
    if len(raw) < 4 * n_words:
        return None
    return [int(w) for w in np.frombuffer(raw, dtype="<i4")]


def dims_fit(dims, max_cells: int) -> bool:
    """Positive dimensions whose product (in Python integers: no wrap-around) is at most max_cells."""
    return all(d > 0 for d in dims) and math.prod(dims) <= max_cells


def checked_header(path: Path, n_words: int, n_dims: int, kind: str,
                   size_of: Callable[[tuple[int, ...]], int], max_cells: int, hint: str = "",
                   check: Callable[[list[int]], None] | None = None) -> list[int]:
    """The header's little-endian int32 words, after checking them and the file size.

    ``kind`` names the format in messages ("a MERL .binary"); the first
    ``n_dims`` words are dimensions, and the file must be exactly
    ``size_of(dims)`` bytes; more than ``max_cells`` cells is refused before
    anything is allocated (sizes are Python integers, so no product wraps).
    ``check`` may refuse the remaining words.
    """
    header_bytes = 4 * n_words
    size = path.stat().st_size
    words = header_words(path, n_words)
    if words is None:
        raise KesclError(f"{path}: {size} bytes is too short for {kind} (the header alone is "
                         f"{header_bytes} bytes); the file is truncated or of another format.")
    dims = tuple(words[:n_dims])
    if any(d <= 0 for d in dims):
        raise KesclError(f"{path}: header dimensions {dims} are not all positive, as those of {kind} "
                         f"are; the file is damaged or of another format{hint}.")
    if math.prod(dims) > max_cells:
        raise KesclError(f"{path}: header dimensions {dims} make {math.prod(dims):,} cells, more than "
                         f"the {max_cells:,} kescl reads in {kind}; the file is damaged or of another "
                         f"format{hint}.")
    if check:
        check(words)
    expected = size_of(dims)
    if size != expected:
        what = "truncated" if size < expected else "longer than its header says"
        raise KesclError(f"{path}: the file is {what}: dimensions {dims} need {expected:,} bytes, "
                         f"found {size:,}.")
    return words
