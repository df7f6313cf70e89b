"""The capture journal: one checksummed JSON record per line, appended and fsynced one by one.

Line 1 is the header (plan, port, device, start time); later lines are white
readings and samples. A run killed at any moment leaves at worst a torn last
line (no terminator, or a checksum that does not match), which opening the
journal discards and truncates away; a damaged line anywhere else is refused.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
from pathlib import Path

from kescl.capture.protocol import seal, unseal
from kescl.errors import KesclError
from kescl.fileio import atomic_write, read_bounded, write_error
from kescl.schema import NONNEG, NUMBER, STRING, numbers, validate

JOURNAL_VERSION = 1
SUFFIX = ".journal"
LOCK_SUFFIX = ".lock"


def journal_path(capture_path) -> Path:
    """Where the journal of a capture being written to ``capture_path`` lives."""
    return Path(str(capture_path) + SUFFIX)


def lock_path(capture_path) -> Path:
    """The lock file held while a capture (or a resume of it) runs."""
    return Path(str(capture_path) + LOCK_SUFFIX)


# A full-plan journal is about 15 MB; a file far larger is not one of ours.
MAX_JOURNAL_BYTES = 256 * 2**20

_SIM_OPTIONS = {"type": "object", "additionalProperties": False,
                "required": ["fabric", "seed", "noise", "fault_rate", "speedup"],
                "properties": {"fabric": STRING, "seed": {"type": "integer"}, "noise": NONNEG,
                               "fault_rate": NONNEG, "speedup": NUMBER}}
HEADER_SCHEMA = {
    "type": "object",
    "required": ["journal", "plan", "port", "device", "started", "white_reference"],
    "properties": {
        "journal": {"const": JOURNAL_VERSION},
        "plan": {"type": "object", "required": ["name", "sha256", "poses"],
                 "properties": {"name": STRING, "sha256": STRING,
                                "poses": {"type": "array", "minItems": 1, "items": numbers(4)}}},
        "port": STRING,
        "sim": {"type": ["object", "null"]},
        "device": {"type": "object", "required": ["maker", "model", "serial", "firmware", "protocol"],
                   "properties": {"maker": STRING, "model": STRING, "serial": STRING, "firmware": STRING,
                                  "protocol": {"type": "integer"}}},
        "started": STRING,
        "white_reference": {"type": "object", "required": ["plate", "reflectance"],
                            "properties": {"plate": STRING,
                                           "reflectance": {"type": "number", "exclusiveMinimum": 0}}},
        "driver": {"type": "object"},
    },
    # the built-in virtual OGM is rebuilt from these options on resume
    "if": {"properties": {"port": {"const": "sim"}}},
    "then": {"properties": {"sim": _SIM_OPTIONS}, "required": ["sim"]},
}
RGB = numbers(3, NONNEG)
THETA = {"type": "number", "minimum": 0, "maximum": 90}
PHI = {"type": "number", "minimum": -360, "maximum": 360}
GEOMETRY = {"type": "array", "prefixItems": [THETA, PHI, THETA, PHI], "minItems": 4, "maxItems": 4}
RECORD_SCHEMA = {
    "type": "object", "required": ["kind"],
    "properties": {"kind": {"enum": ["session", "white", "sample"]}},
    "allOf": [
        {"if": {"properties": {"kind": {"const": "session"}}},
         "then": {"required": ["started", "time", "remaining"],
                  "properties": {"started": STRING, "time": NUMBER,
                                 "remaining": {"type": "integer", "minimum": 0}}}},
        {"if": {"properties": {"kind": {"const": "white"}}},
         "then": {"required": ["theta_i", "rate", "raw", "spread", "exposure_ms", "time"],
                  "properties": {"theta_i": NUMBER, "rate": RGB, "raw": RGB, "spread": RGB,
                                 "exposure_ms": {"type": "number", "exclusiveMinimum": 0},
                                 "roi_pixels": {"type": ["integer", "null"]}, "time": NUMBER}}},
        {"if": {"properties": {"kind": {"const": "sample"}}},
         "then": {"required": ["i", "pos", "geometry", "f", "raw", "spread", "exposure_ms", "white", "time"],
                  "properties": {"i": {"type": "integer", "minimum": 0}, "pos": numbers(4),
                                 "geometry": GEOMETRY, "f": RGB, "raw": RGB, "spread": RGB,
                                 "exposure_ms": {"type": "number", "exclusiveMinimum": 0},
                                 "white": RGB, "time": NUMBER}}},
    ],
}


class JournalWriteError(KesclError):
    """The journal could not be appended to (disk full, I/O error); it was left intact."""


@contextlib.contextmanager
def capture_lock(capture_path):
    """Hold an exclusive flock on NAME.lock for as long as a capture of NAME runs.

    A second capture or resume of the same name is refused at once. The lock
    file is removed on the way out; a run killed with SIGKILL leaves it behind,
    unlocked (the kernel drops flocks with the process), so it never blocks a
    later run. After locking we check that the file we hold is still the one
    at the path (a finishing run may have unlinked it meanwhile).
    """
    path = lock_path(capture_path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise write_error(capture_path, exc) from None
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as exc:
            raise write_error(capture_path, exc) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 32).decode("ascii", "replace").strip()
            os.close(fd)
            raise KesclError(f"another kescl capture{f' (pid {holder})' if holder.isdigit() else ''} is "
                             f"writing {capture_path} right now; wait for it to finish, or stop it and "
                             f"resume with `kescl capture --resume {capture_path}`.") from None
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)                                # we locked a file already unlinked: try again
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield path
    finally:
        with contextlib.suppress(OSError):
            os.unlink(path)
        os.close(fd)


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
        self._size = os.fstat(self._fh.fileno()).st_size   # bytes of complete records

    @classmethod
    def create(cls, path, header: dict) -> "Journal":
        """A new journal holding only ``header``, written atomically so it is never half there."""
        path = Path(path)
        with atomic_write(path, "wb") as fh:
            fh.write(_line({"journal": JOURNAL_VERSION, **header}))
        return cls(path, header, [])

    @classmethod
    def open(cls, path, *, check_content: bool = True) -> "Journal":
        """Reopen a journal for resuming: drop a torn last line, refuse damage elsewhere.

        ``check_content`` checks the header and records against the capture
        journal's schemas (off only for tests of the line mechanics).
        """
        path = Path(path)
        data = read_bounded(path, MAX_JOURNAL_BYTES, "a capture journal")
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
        # Good checksums say the bytes are as written, not that kescl wrote them: check the content.
        end = ", so it cannot be resumed safely"
        if check_content:
            validate(parsed[0], HEADER_SCHEMA, f"journal {path} line 1", "the header", end)
            for number, record in enumerate(parsed[1:], start=2):
                validate(record, RECORD_SCHEMA, f"journal {path} line {number}", "the record", end)
        if good_bytes != len(data):
            with open(path, "r+b") as fh:                     # cut the torn tail before appending
                fh.truncate(good_bytes)
                os.fsync(fh.fileno())
        header = {k: v for k, v in parsed[0].items() if k != "journal"}
        return cls(path, header, parsed[1:])

    def append(self, record: dict) -> None:
        """Write one record and fsync it; on a write error cut back to the last complete record."""
        line = _line(record)
        fd = self._fh.fileno()
        try:
            view = memoryview(line)
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        except OSError as exc:
            with contextlib.suppress(OSError):     # freeing the torn bytes needs no space
                os.ftruncate(fd, self._size)
                os.fsync(fd)
            raise JournalWriteError(str(write_error(self.path, exc)).replace(
                "; nothing was written.", "; the journal keeps every record before this one.")) from None
        self._size += len(line)
        self.records.append(record)

    def close(self) -> None:
        self._fh.close()

    def remove(self) -> None:
        self.close()
        self.path.unlink(missing_ok=True)
