"""Run corpus cases against the kescl CLI, in this process, under a memory cap and a timeout.

    python -m hostile.runner CASES.json RESULTS.json [--memory-gib N] [--timeout S]

(with tests/ on PYTHONPATH). Each command of each case runs in a fresh folder
holding the case's files. A bad case passes when the command exits non-zero
with no traceback, its last line names the input, no file was added to the
folder and every input is unchanged; a control passes when it exits 0.
Results are one JSON object per command; the process's peak RSS over the bad cases
(run first, before the controls) is recorded.
"""

from __future__ import annotations

import gc
import hashlib
import json
import os
import re
import resource
import shutil
import signal
import sys
import tempfile
import time
from pathlib import Path

from hostile import Case


class Hang(BaseException):
    """Raised by the alarm: not an Exception, so no handler in kescl swallows it."""


def _alarm(*_):
    raise Hang()


def materialise(case: Case, folder: Path) -> None:
    for name in case.folders:
        (folder / name).mkdir()
    for name, data in case.files.items():
        (folder / name).write_bytes(data)
    for name, size in case.sparse.items():  # holes after the file's own bytes, if it has any
        with open(folder / name, "r+b" if name in case.files else "wb") as fh:
            fh.truncate(size)
            fh.seek(size)
            fh.write(case.tails.get(name, b""))
    for name, target in case.links.items():
        os.symlink(target, folder / name)


def snapshot(folder: Path) -> dict:
    """Name -> content hash (links: their target; large sparse files: size and mtime)."""
    out = {}
    for p in sorted(folder.iterdir()):
        if p.is_symlink():
            out[p.name] = "link:" + os.readlink(p)
        elif p.is_dir():
            out[p.name] = "dir:" + ",".join(sorted(q.name for q in p.iterdir()))
        elif p.stat().st_size > 1 << 28:
            st = p.stat()
            out[p.name] = f"big:{st.st_size}:{st.st_mtime_ns}"
        else:  # hashed in chunks: the runner's own reads must not count in the peak
            with open(p, "rb") as fh:
                out[p.name] = hashlib.file_digest(fh, "sha256").hexdigest()
    return out


def run_command(case: Case, args: list[str], folder: Path, timeout: float) -> dict:
    from click.testing import CliRunner

    from kescl.cli import main

    # {name} is that file's path in the case's folder (inputs and outputs alike)
    argv = [re.sub(r"\{([^{}/]+)\}", lambda m: str(folder / m.group(1)), a) for a in args]
    before = snapshot(folder)
    started = time.monotonic()
    signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, timeout)
    try:
        result = CliRunner().invoke(main, argv)
        hung = False
    except Hang:
        result, hung = None, True
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
    # A kescl command is a process of its own: what its exception's frames hold (a table read
    # before it was refused) would otherwise stay until the cycle collector runs, adding the
    # previous commands' arrays to this one's peak.
    gc.collect()
    seconds = time.monotonic() - started
    row = {"format": case.format, "case": case.name, "command": args[0], "valid": case.valid,
           "seconds": round(seconds, 3)}
    if hung:
        return {**row, "ok": False, "problem": f"no answer within {timeout:g} s"}
    output = result.output
    last = output.strip().splitlines()[-1] if output.strip() else ""
    exc = result.exception
    if exc is not None and not isinstance(exc, SystemExit):
        import traceback
        tail = "".join(traceback.format_exception(exc)).strip().splitlines()[-1]
        return {**row, "ok": False, "problem": f"traceback: {tail}", "message": last}
    after = snapshot(folder)
    if case.valid:
        ok = result.exit_code == 0
        return {**row, "ok": ok, "problem": "" if ok else f"control failed (exit {result.exit_code})",
                "message": last}
    problems = []
    if result.exit_code == 0:
        problems.append("exit 0")
    if "Traceback" in output:
        problems.append("traceback in the output")
    if case.subject and case.subject not in last:
        problems.append("the message does not name the input")
    added = sorted(set(after) - set(before))
    if added:
        problems.append(f"left {', '.join(added)}")
    changed = sorted(k for k in before if after.get(k) != before[k])
    if changed:
        problems.append(f"changed {', '.join(changed)}")
    return {**row, "ok": not problems, "problem": "; ".join(problems), "message": last}


def peak_rss() -> int:
    """This program's peak resident memory in bytes: VmHWM of its own address space. (Not
    getrusage's ru_maxrss, which Linux carries across exec from the forked parent, here
    pytest's whole process.)"""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    cases_path, results_path = argv[0], argv[1]
    memory_gib = float(argv[argv.index("--memory-gib") + 1]) if "--memory-gib" in argv else 2.0
    timeout = float(argv[argv.index("--timeout") + 1]) if "--timeout" in argv else 60.0
    cap = int(memory_gib * 2**30)
    resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
    os.environ.setdefault("TQDM_DISABLE", "1")
    cases = [Case.from_json(d) for d in json.loads(Path(cases_path).read_text())]
    rows = [None] * sum(len(c.commands) for c in cases)
    order = [(k, j, n) for n, (k, j) in enumerate((k, j) for k, c in enumerate(cases)
                                                   for j in range(len(c.commands)))]
    # Bad cases first, and the peak read before the controls run: "peak memory" is what bad
    # input costs, while a valid control may compile OpenCL kernels (LLVM's own ~1 GiB
    # when PoCL's cache is cold).
    order.sort(key=lambda t: cases[t[0]].valid)
    peak = 0
    with tempfile.TemporaryDirectory(prefix="kescl-hostile-") as tmp:
        for k, j, n in order:
            if cases[k].valid and not peak:
                peak = peak_rss()
            folder = Path(tmp) / f"{k}-{j}"
            folder.mkdir()
            materialise(cases[k], folder)
            rows[n] = run_command(cases[k], cases[k].commands[j], folder, timeout)
            shutil.rmtree(folder, ignore_errors=True)
    peak = peak or peak_rss()
    Path(results_path).write_text(json.dumps({"rows": rows, "peak_rss_bytes": peak}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
