"""The capture journal: one checksummed JSON record per line, appended and fsynced one by one.

Line 1 is the header (plan, port, device, start time); later lines are white
readings and samples. A run killed at any moment leaves at worst a torn last
line (no terminator, or a checksum that does not match), which opening the
journal discards and truncates away; a damaged line anywhere else is refused.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from kescl.capture.protocol import seal, unseal
from kescl.errors import KesclError
from kescl.fileio import atomic_write

JOURNAL_VERSION = 1
SUFFIX = ".journal"


def journal_path(capture_path) -> Path:
    """Where the journal of a capture being written to ``capture_path`` lives."""
    return Path(str(capture_path) + SUFFIX)


def _line(record: dict) -> bytes:
    return seal(json.dumps(record, separators=(",", ":"), allow_nan=False).encode("ascii"))


def _parse(line: bytes) -> dict | None:
    try:
        record = json.loads(unseal(line))
    except ValueError:                  # FrameError (a torn or damaged line) is one too
        return None
    return record if isinstance(record, dict) else None


class Journal:
    """An open journal: ``append`` writes one record and makes it durable before returning."""

    def __init__(self, path: Path, header: dict, records: list[dict]):
        self.path = path
        self.header = header
        self.records = records
        self._fh = open(path, "ab", buffering=0)

    @classmethod
    def create(cls, path, header: dict) -> "Journal":
        """A new journal holding only ``header``, written atomically so it is never half there."""
        path = Path(path)
        with atomic_write(path, "wb") as fh:
            fh.write(_line({"journal": JOURNAL_VERSION, **header}))
        return cls(path, header, [])

    @classmethod
    def open(cls, path) -> "Journal":
        """Reopen a journal for resuming: drop a torn last line, refuse damage elsewhere."""
        path = Path(path)
        data = path.read_bytes()
        lines = data.split(b"\n")
        good_bytes = 0
        parsed = []
        for number, raw in enumerate(lines[:-1], start=1):   # lines[-1] follows the last terminator
            record = _parse(raw)
            if record is None:
                if number == len(lines) - 1:
                    break                                     # the last complete line: torn
                raise KesclError(f"journal {path} is damaged at line {number} (a checksum does not "
                                 f"match), so it cannot be resumed safely.")
            parsed.append(record)
            good_bytes += len(raw) + 1
        if not parsed or parsed[0].get("journal") != JOURNAL_VERSION:
            raise KesclError(f"{path} is not a kescl capture journal (version {JOURNAL_VERSION}).")
        if good_bytes != len(data):
            with open(path, "r+b") as fh:                     # cut the torn tail before appending
                fh.truncate(good_bytes)
                os.fsync(fh.fileno())
        header = {k: v for k, v in parsed[0].items() if k != "journal"}
        return cls(path, header, parsed[1:])

    def append(self, record: dict) -> None:
        self._fh.write(_line(record))
        os.fsync(self._fh.fileno())
        self.records.append(record)

    def close(self) -> None:
        self._fh.close()

    def remove(self) -> None:
        self.close()
        self.path.unlink(missing_ok=True)
