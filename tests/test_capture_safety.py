"""Captures that survive their environment: twins on one name, full disks, faulty links on resume,
journals with good checksums and bad content, and plan poses finer than the axes.

The device is the virtual OGM on a real pseudo-terminal (`--port sim`), as in test_capture_driver.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from click.testing import CliRunner

from fsfaults import fill, small_disk
from kescl.capture import read_capture, run_capture
from kescl.capture.device import MAX_SPEEDUP, SimOptions, VirtualOGM
from kescl.capture.journal import _line, journal_path, lock_path
from kescl.capture.plans import canonical_poses, specular_plan
from kescl.cli import main
from kescl.errors import KesclError

KESCL = [sys.executable, "-c", "from kescl.cli import main; main()"]
SPECULAR = canonical_poses(specular_plan())


def _journal_lines(path):
    data = path.read_bytes()
    assert data.endswith(b"\n"), "the journal has a torn tail"
    return data.split(b"\n")[:-1]


def _assert_every_pose_once(cap, poses):
    got = canonical_poses(np.column_stack([cap.theta_i, cap.phi_i, cap.theta_o, cap.phi_o]))
    np.testing.assert_allclose(got, poses, atol=1e-9)


def _wait_for(predicate, seconds=60.0):
    deadline = time.monotonic() + seconds
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.005)


def test_two_captures_to_one_name_one_runs_one_is_refused(tmp_path):
    out = tmp_path / "twin.capture"
    args = ["capture", "--port", "sim", "--plan", "specular", "-o", str(out), "--sim-speedup", "1000"]
    first = subprocess.Popen(KESCL + args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for(lambda: journal_path(out).exists())
        first.send_signal(signal.SIGSTOP)        # holds its lock, however slowly the twins start
        started = time.monotonic()
        second = subprocess.run(KESCL + args + ["--force"], capture_output=True, text=True, timeout=60)
        assert second.returncode == 1 and "Traceback" not in second.stderr
        assert f"another kescl capture (pid {first.pid}) is writing {out}" in second.stderr
        resumed = subprocess.run(KESCL + ["capture", "--resume", str(out)], capture_output=True,
                                 text=True, timeout=60)
        assert resumed.returncode == 1 and "another kescl capture" in resumed.stderr
        assert time.monotonic() - started < 20                   # refused at once, not after waiting
        assert first.poll() is None                              # the first still runs
    finally:
        first.send_signal(signal.SIGCONT)
        _, err = first.communicate(timeout=120)
    assert first.returncode == 0, err
    _assert_every_pose_once(read_capture(out), SPECULAR)
    assert not journal_path(out).exists() and not lock_path(out).exists()


def test_two_resumes_of_one_journal_at_once_leave_a_resumable_capture(tmp_path):
    out = tmp_path / "r.capture"
    proc = subprocess.Popen(KESCL + ["capture", "--port", "sim", "--plan", "specular", "-o", str(out),
                                     "--sim-speedup", "300"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    _wait_for(lambda: journal_path(out).exists() and journal_path(out).read_bytes().count(b'"sample"') >= 5)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    resume = KESCL + ["capture", "--resume", str(out)]
    a = subprocess.Popen(resume, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    b = subprocess.Popen(resume, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    a_err, b_err = a.communicate(timeout=120)[1], b.communicate(timeout=120)[1]
    assert sorted([a.returncode, b.returncode]) == [0, 1], (a_err, b_err)
    refusal = a_err if a.returncode else b_err        # locked out, or (if it started late) told it is done
    assert "another kescl capture" in refusal or "the capture is complete" in refusal, refusal
    _assert_every_pose_once(read_capture(out), SPECULAR)


def test_a_sigkilled_capture_leaves_an_unlocked_lock_that_the_resume_takes_over(tmp_path):
    """formats/capture.md: a run stopped by SIGTERM removes NAME.capture.lock; a SIGKILLed one
    cannot, but the kernel has dropped its flock, so the file (holding the dead run's pid)
    blocks nothing, and the resume that takes it over removes it when the capture is complete."""
    import fcntl

    out = tmp_path / "k.capture"

    def run_until(samples, sig, *args):
        proc = subprocess.Popen(KESCL + ["capture", *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        _wait_for(lambda: journal_path(out).exists()
                  and journal_path(out).read_bytes().count(b'"sample"') >= samples)
        proc.send_signal(sig)
        return proc.wait(timeout=60), proc.pid

    code, _ = run_until(5, signal.SIGTERM, "--port", "sim", "--plan", "specular", "-o", str(out),
                        "--sim-speedup", "300")
    assert code == 130 and journal_path(out).exists() and not lock_path(out).exists()
    code, pid = run_until(10, signal.SIGKILL, "--resume", str(out))
    assert code == -signal.SIGKILL
    lock = lock_path(out)
    assert lock.read_text().strip() == str(pid)                 # the dead run's pid, left behind
    with open(lock, "rb") as fh:                                 # and not locked by anyone
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        fcntl.flock(fh, fcntl.LOCK_UN)
    resumed = subprocess.run(KESCL + ["capture", "--resume", str(out)], capture_output=True, text=True,
                             timeout=120)
    assert resumed.returncode == 0, resumed.stderr
    _assert_every_pose_once(read_capture(out), SPECULAR)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["k.capture"]   # no journal, no lock


def _capture_on_a_full_disk(folder, limit_bytes=None):
    """Capture the specular plan into ``folder`` until the disk (or the file-size limit) runs out."""
    code = ("import resource, sys\n"
            "if sys.argv[2] != '0':\n"
            "    resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[2]),) * 2)\n"
            "from kescl.cli import main\n"
            "main(['capture', '--port', 'sim', '--plan', 'specular', '-o', sys.argv[1]])\n")
    return subprocess.run([sys.executable, "-c", code, str(folder / "d.capture"), str(limit_bytes or 0)],
                          capture_output=True, text=True, timeout=120)


def test_a_full_disk_mid_capture_is_a_sentence_and_a_resume_completes(tmp_path):
    with small_disk(tmp_path, 256) as disk:
        if disk is not None:
            fill(disk, leave=40 * 1024)          # room for the header and some of the samples
            r = _capture_on_a_full_disk(disk)
            why = "the disk is full"
        else:                                    # no mount without root: the file-size limit instead
            disk = tmp_path
            r = _capture_on_a_full_disk(disk, limit_bytes=40 * 1024)
            why = "exceed the size"
        out = disk / "d.capture"
        assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
        message = r.stderr.strip().splitlines()[-1]
        assert message.startswith(f"kescl: error: cannot write {journal_path(out)}: {why}"), message
        assert f"kescl capture --resume {out}" in message
        lines = _journal_lines(journal_path(out))            # no torn tail
        kept = sum(b'"kind":"sample"' in line for line in lines)
        assert 0 < kept < 116
        assert sorted(p.name for p in disk.iterdir()) == sorted(["d.capture.journal"] +
                                                                (["filler"] if why.startswith("the disk") else []))
        (disk / "filler").unlink(missing_ok=True)
        with open(journal_path(out), "ab") as fh:            # and a crash's torn tail on top of it
            fh.write(b'{"kind":"sample","i":3,"f":[0.')
        done = CliRunner().invoke(main, ["capture", "--resume", str(out)])
        assert done.exit_code == 0, done.output
        assert f"116 samples, {kept} already in the journal" in done.output
        _assert_every_pose_once(read_capture(out), SPECULAR)


def test_the_virtual_device_does_not_replay_its_fault_stream_on_resume():
    opts = SimOptions(seed=3, fault_rate=0.5)
    reply = b"0001 OK 1.0*ABCD\n"

    def faults(device):
        return [device.transmit(reply) is None for _ in range(200)]

    assert faults(VirtualOGM(opts)) == faults(VirtualOGM(opts))                  # deterministic...
    assert faults(VirtualOGM(opts, session=1)) != faults(VirtualOGM(opts))       # ...but not replayed
    assert faults(VirtualOGM(opts, session=1)) != faults(VirtualOGM(opts, session=2))


def test_resumes_at_a_50_percent_fault_rate_make_progress(tmp_path):
    plan = tmp_path / "few.plan"
    plan.write_text("60 0 30 180\n45 90 45 270\n30 45 60 225\n0 0 45 90\n45 0 45 180\n")
    out = tmp_path / "f.capture"
    # With seed 1 the first session stops at a READ; a device replaying that session's fault
    # stream stops every resume at the same READ (tried: 30 resumes, no new sample).
    sim = SimOptions(seed=1, fault_rate=0.5, speedup=MAX_SPEEDUP)
    failures = 0
    for _attempt in range(30):
        resume = journal_path(out).exists()          # a failure before the journal's first line restarts
        try:
            run_capture(out, None if resume else str(plan), None if resume else "sim", sim=sim,
                        timeout=0.02, retries=4, resume=resume)
            break
        except KesclError as exc:
            assert "did not answer" in str(exc), exc
            failures += 1
    assert out.exists(), "never completed"
    cap = read_capture(out)
    assert cap.n == 5 and failures >= 1 and cap.meta["sessions"] >= 2


def _journal(path, header: dict, records=()):
    path.write_bytes(b"".join(_line(r) for r in [{"journal": 1, **header}, *records]))


GOOD_HEADER = {"plan": {"name": "p", "sha256": "0" * 64, "poses": [[45.0, 0.0, 45.0, 180.0]]},
               "port": "sim", "sim": SimOptions().to_dict(),
               "device": {"maker": "KESCL", "model": "VOGM-4", "serial": "SIM0000", "firmware": "1.0",
                          "protocol": 1},
               "started": "2026-01-01T00:00:00+00:00",
               "white_reference": {"plate": "VWR-99-001", "reflectance": 0.99}}
SAMPLE = {"kind": "sample", "i": 0, "pos": [45.0, 0.0, -45.0, 0.0], "geometry": [45.0, 0.0, 45.0, 180.0],
          "f": [0.1, 0.1, 0.1], "raw": [1.0, 1.0, 1.0], "spread": [0.1, 0.1, 0.1], "exposure_ms": 1.0,
          "white": [1.0, 1.0, 1.0], "time": 1.0}


@pytest.mark.parametrize("header, records, fragments", [
    ({k: v for k, v in GOOD_HEADER.items() if k != "plan"}, [], ["line 1", "'plan' is missing"]),
    ({**GOOD_HEADER, "plan": {"name": "p", "sha256": "x", "poses": [[45, 0, 45]]}}, [],
     ["line 1", "plan.poses[0]", "at least 4"]),
    ({**GOOD_HEADER, "sim": {"fabric": "satin"}}, [], ["line 1", "sim"]),
    ({**GOOD_HEADER, "device": "KESCL VOGM-4"}, [], ["line 1", "device", "must be an object"]),
    (GOOD_HEADER, [{**SAMPLE, "i": "0"}], ["line 2", "'i'", "must be an integer"]),
    (GOOD_HEADER, [{**SAMPLE, "f": [0.1]}], ["line 2", "'f'", "at least 3"]),
    (GOOD_HEADER, [{"kind": "sample", "i": 0}], ["line 2", "is missing"]),
    (GOOD_HEADER, [{"kind": "teleport"}], ["line 2", "'kind'"]),
    (GOOD_HEADER, [{**SAMPLE, "exposure_ms": True}], ["line 2", "exposure_ms", "true"]),
])
def test_journals_with_good_checksums_and_bad_content_are_refused(tmp_path, header, records, fragments):
    out = tmp_path / "j.capture"
    _journal(journal_path(out), header, records)
    before = journal_path(out).read_bytes()
    r = CliRunner().invoke(main, ["capture", "--resume", str(out)])
    assert r.exit_code == 1 and "Traceback" not in r.output, r.output
    text = r.output.strip()
    assert len(text.splitlines()) == 1 and text.startswith(f"kescl: error: journal {journal_path(out)}")
    for f in fragments + ["cannot be resumed safely"]:
        assert f in text, text
    assert journal_path(out).read_bytes() == before and not out.exists()


def test_plan_poses_closer_than_the_axes_resolution_are_refused(tmp_path):
    plan = tmp_path / "fine.plan"
    plan.write_text("45 0 45 180\n30 0 30 180\n45 0.0004 45 180.0004\n")
    r = CliRunner().invoke(main, ["capture", "--port", "sim", "--plan", str(plan), "-o",
                                  str(tmp_path / "x.capture")])
    assert r.exit_code == 1, r.output
    assert f"{plan} line 3: the pose is closer to the pose of line 1 than the axes' 0.001 degree" in r.output
    assert os.listdir(tmp_path) == ["fine.plan"]
