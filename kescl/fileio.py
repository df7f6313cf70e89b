"""Safe file handling: the overwrite policy, atomic writes, bounded reads, and filesystem
errors as sentences.

The overwrite policy (README, "Outputs and inputs"): a command refuses to
replace an existing file unless ``--force`` is given, and no output may
resolve to one of the command's inputs or their sidecar files, even with
``--force``. Commands call :func:`check_outputs` before any work and write
through :func:`atomic_write` (or :func:`atomic_path` for libraries that want
a file name); inside :func:`commit_together` several outputs appear together
or not at all.
"""

from __future__ import annotations

import contextlib
import contextvars
import errno
import hashlib
import os
import secrets
import stat
from pathlib import Path
from typing import IO, Iterable, Iterator

from kescl.errors import KesclError

# Files that belong to an input and must never be written over by a command that reads it:
# a capture's journal and its lock (kescl/capture/journal.py).
SIDECAR_SUFFIXES = (".journal", ".lock")

MAX_NAME_BYTES = 255          # NAME_MAX of every filesystem kescl writes to

# Why a write failed, in words, by errno (the rest fall back to strerror).
_WRITE_ERRORS = {
    errno.EROFS: "the filesystem is read-only",
    errno.ENOSPC: "the disk is full",
    errno.EDQUOT: "the disk quota is exhausted",
    errno.EFBIG: "the file would exceed the size this process may write",
    errno.EACCES: "permission denied",
    errno.EPERM: "permission denied",
    errno.ENOTDIR: "a part of its folder path is a file, not a folder",
    errno.EEXIST: "a part of its folder path is a file, not a folder",
    errno.ENAMETOOLONG: "the name is too long for the filesystem",
    errno.EISDIR: "it is a folder",
    errno.EIO: "the device reported an input/output error",
}


def write_error(path, exc: OSError) -> KesclError:
    """One sentence naming the output ``path`` (never a temporary name) and why it cannot be written."""
    why = _WRITE_ERRORS.get(exc.errno) or (exc.strerror or str(exc)).lower()
    return KesclError(f"cannot write {path}: {why}; nothing was written.")


def sidecars(path) -> list[Path]:
    """The files that belong to ``path`` (see SIDECAR_SUFFIXES)."""
    return [Path(str(path) + s) for s in SIDECAR_SUFFIXES]


def _same_file(a: str, b: str) -> bool:
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)             # hard links
    except OSError:
        return False


def check_outputs(outputs: Iterable, inputs: Iterable = (), *, force: bool = False) -> list[Path]:
    """Enforce the overwrite policy before a command does any work; returns the outputs as Paths.

    ``outputs``: every file the command will write (None entries are skipped);
    ``inputs``: every file it reads (None and "-" skipped). Refuses, with one
    sentence: an output that resolves (symbolic or hard links included) to an
    input or an input's sidecar file, even with ``force``; an output given
    twice; an output that is a folder; and an existing output unless ``force``.
    """
    outs = [Path(o) for o in outputs if o is not None and str(o) != "-"]
    ins = [Path(i) for i in inputs if i is not None and str(i) != "-"]
    protected = [(i, i) for i in ins] + [(s, i) for i in ins for s in sidecars(i)]
    seen: list[Path] = []
    for out in outs:
        for guarded, owner in protected:
            if _same_file(str(out), str(guarded)):
                what = "the input" if guarded == owner else f"a file of the input {owner}:"
                raise KesclError(f"refusing to write {out}: it is {what} {guarded}; "
                                 f"choose another output name (--force never replaces an input).")
        for earlier in seen:
            if _same_file(str(out), str(earlier)):
                raise KesclError(f"{out} is named as two of this command's outputs; give each its own name.")
        seen.append(out)
        if out.is_dir():
            raise KesclError(f"{out} is a folder; give a file name for the output.")
        if (out.exists() or out.is_symlink()) and not force:
            raise KesclError(f"{out} already exists; choose another name or pass --force to replace it.")
        _check_folder(out)
    return outs


def _check_folder(out: Path) -> None:
    """Refuse before any work an output whose folder cannot hold it (a fit is not lost at the end)."""
    folder = out.absolute().parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent                     # the nearest existing ancestor; the rest is made
    if not folder.is_dir():
        raise write_error(out, OSError(errno.ENOTDIR, "not a folder"))
    if not os.access(folder, os.W_OK | os.X_OK):   # EROFS, or no permission (root passes this one)
        try:
            read_only = os.statvfs(folder).f_flag & os.ST_RDONLY
        except OSError:
            read_only = False
        raise write_error(out, OSError(errno.EROFS if read_only else errno.EACCES, "not writable"))


# --- atomic writes --------------------------------------------------------------------------

# Inside commit_together(): (temporary, final) pairs waiting to be renamed at the end.
_pending: contextvars.ContextVar[list | None] = contextvars.ContextVar("kescl_pending", default=None)


@contextlib.contextmanager
def commit_together() -> Iterator[None]:
    """Outputs written inside appear together when the block succeeds, none of them if it fails.

    Each atomic write inside keeps its finished temporary file; the renames
    happen at the end (so a command that writes a PNG and an EXR leaves
    neither when the second fails). Nests: the outermost block commits.
    """
    if _pending.get() is not None:
        yield
        return
    token = _pending.set([])
    try:
        yield
        pending = _pending.get()
        for tmp, final in pending:
            try:
                os.replace(tmp, final)
            except OSError as exc:
                raise write_error(final, exc) from None
        pending.clear()
    finally:
        for tmp, _ in _pending.get():
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        _pending.reset(token)


def pending_or_exists(path) -> bool:
    """True when ``path`` exists or is waiting to be committed by the enclosing commit_together()."""
    pending = _pending.get() or []
    return Path(path).exists() or any(os.path.abspath(final) == os.path.abspath(path) for _, final in pending)


def _temp_name(path: Path, suffix: str | None = None) -> Path:
    """A hidden temporary name beside ``path`` that is legal wherever ``path`` is.

    It keeps the output's suffix (USD picks its writer by extension) and as
    much of its stem as fits in MAX_NAME_BYTES, so a 250-byte output name
    still gets a temporary name.
    """
    tag = "." + secrets.token_hex(4) + ".tmp"
    if suffix is None:
        suffix = path.suffix if len(path.suffix.encode()) <= 16 else ""
    room = MAX_NAME_BYTES - 1 - len(tag.encode()) - len(suffix.encode())
    stem = path.name[:len(path.name) - len(path.suffix)] if suffix and path.suffix == suffix else path.name
    stem = stem.encode()[:max(room, 0)].decode(errors="ignore")
    return path.with_name(f".{stem}{tag}{suffix}")


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """A temporary file name beside ``path`` for a writer that wants a name (USD, OpenEXR).

    The temporary name ends in ``suffix`` (default: the output's own), for
    writers that choose the format by extension.
    On success the file is fsynced and renamed over ``path`` (or, inside
    commit_together(), at its end); on any failure it is removed and ``path``
    is untouched. Filesystem errors become one sentence naming ``path``.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise write_error(path, exc) from None
    tmp = _temp_name(path, suffix)
    try:
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))  # umask applies
        except OSError as exc:
            raise write_error(path, exc) from None
        yield tmp
        try:
            os.chmod(tmp, 0o666 & ~_umask())         # the writer may have replaced our file
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
            _commit(tmp, path)
        except OSError as exc:
            raise write_error(path, exc) from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _commit(tmp: Path, path: Path) -> None:
    pending = _pending.get()
    if pending is None:
        os.replace(tmp, path)
    else:
        pending.append((tmp, path))


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO]:
    """Open a temporary file beside ``path``; on success fsync and rename it over ``path``.

    On any exception the temporary file is removed and ``path`` is untouched,
    so a killed or failed run never leaves a half-written table behind. A
    filesystem error (read-only, full, permission, not a folder, name too
    long) becomes one sentence naming ``path``.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise write_error(path, exc) from None
    tmp = _temp_name(path, "")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)   # the umask applies
    except OSError as exc:
        raise write_error(path, exc) from None
    try:
        try:
            with os.fdopen(fd, mode) as fh:
                yield fh
                fh.flush()
                os.fsync(fh.fileno())
            _commit(tmp, path)
        except OSError as exc:
            if exc.errno in _WRITE_ERRORS:
                raise write_error(path, exc) from None
            raise
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# --- bounded reads --------------------------------------------------------------------------

def read_bounded(path, limit: int, what: str) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes; one sentence naming it otherwise.

    Refuses folders, device files and FIFOs (``/dev/zero`` would read without
    end) before reading, and never reads more than ``limit`` + 1 bytes.
    """
    path = Path(path)
    try:
        st = os.stat(path)
        if stat.S_ISDIR(st.st_mode):
            raise KesclError(f"{path} is a folder, not {what}.")
        if not stat.S_ISREG(st.st_mode):
            raise KesclError(f"{path} is not a regular file (a device or a pipe), so it cannot be {what}.")
        with open(path, "rb") as fh:
            data = fh.read(limit + 1)
    except FileNotFoundError:
        raise KesclError(f"{path}: no such file; check the path.") from None
    except PermissionError:
        raise KesclError(f"{path}: permission denied reading {what}.") from None
    except OSError as exc:
        raise KesclError(f"cannot read {path} ({exc.strerror or exc}).") from None
    if len(data) > limit:
        raise KesclError(f"{path} is larger than {_size(limit)}, the most kescl reads as {what}.")
    return data


def _size(n: int) -> str:
    return f"{n / 2**20:g} MiB" if n >= 2**20 else f"{n} bytes"


def resource_dir(package: str, top_level: str):
    """A resource folder shipped as a package (kescl.kernels, kescl.examples).

    Installed, it is the package; run from a source checkout without an
    install, the top-level folder of the repository is used.
    """
    from importlib import resources

    try:
        return resources.files(package)
    except ModuleNotFoundError:
        return Path(__file__).resolve().parent.parent / top_level


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    """Hex SHA-256 of a file's bytes (content hashes for provenance and rerun skipping)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()
