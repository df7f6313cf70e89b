"""Real filesystems that fail: a tiny or read-only tmpfs (root), else what an ordinary user has.

As root (the test machines) a tmpfs of a few kilobytes gives a genuinely full
disk and a read-only mount gives EROFS. Without root, a full disk is the
process's RLIMIT_FSIZE (EFBIG) and a read-only folder is a chmod 555 one.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
from pathlib import Path


def _mount(where: Path, options: str) -> bool:
    if os.geteuid() != 0:
        return False
    where.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(where)],
                       capture_output=True)
    return r.returncode == 0


@contextlib.contextmanager
def read_only_folder(base: Path):
    """A folder kescl cannot write into (read-only tmpfs as root, chmod 555 otherwise)."""
    where = base / "ro"
    mounted = _mount(where, "ro,size=1m")
    if not mounted:
        where.mkdir(parents=True, exist_ok=True)
        where.chmod(0o555)
    try:
        yield where
    finally:
        if mounted:
            subprocess.run(["umount", str(where)], check=True)
        else:
            where.chmod(0o755)


@contextlib.contextmanager
def small_disk(base: Path, kib: int):
    """A folder on a filesystem of ``kib`` KiB, or None when this user cannot mount one."""
    where = base / f"disk{kib}k"
    if not _mount(where, f"size={kib}k"):
        yield None
        return
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=True)


def fill(folder: Path, leave: int = 0) -> None:
    """Fill ``folder``'s filesystem, leaving about ``leave`` bytes."""
    st = os.statvfs(folder)
    free = st.f_bavail * st.f_frsize - leave
    if free > 0:
        with open(folder / "filler", "wb") as fh:
            with contextlib.suppress(OSError):
                fh.write(b"\0" * free)
