"""Capturing from the virtual OGM over real pseudo-terminals: accuracy, faults, kills and resumes.

Nothing here mocks the serial port: the device runs in a thread on a pty
(capture_sim, `--port sim`), in its own `kescl ogm-sim` process on a pty, or
on a TCP socket reached through pyserial's socket://.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from click.testing import CliRunner

from kescl.capture import capture_sim, read_capture, run_capture
from kescl.capture.device import MAX_SPEEDUP, SimOptions, TcpServer, VirtualOGM
from kescl.capture.fabric import VirtualFabric
from kescl.capture.journal import journal_path
from kescl.capture.plans import canonical_poses, specular_plan
from kescl.cli import main
from kescl.errors import KesclError

KESCL = [sys.executable, "-c", "from kescl.cli import main; main()"]
SPECULAR = canonical_poses(specular_plan())


def noise_sigma(cap) -> np.ndarray:
    """Standard deviation (N, 3) of each calibrated value implied by the stored readings.

    A value is (sample rate / white rate) * rho/pi; each rate is an ROI mean of
    `roi_pixels` pixels whose spread the file stores, so the relative variances add.
    """
    npix = cap.meta["roi_pixels"]
    whites = cap.meta["white_reference"]["readings"]
    by_rate = {tuple(w["rate"]): w for w in whites}
    w = [by_rate[tuple(row)] for row in cap.white.tolist()]
    w_rel = np.array([np.array(x["spread"]) / np.array(x["raw"]) for x in w])
    rel2 = ((cap.spread / cap.raw) ** 2 + w_rel ** 2) / npix
    return cap.value * np.sqrt(rel2)


def _z_against_truth(cap, fabric="satin"):
    true = VirtualFabric(fabric).true_brdf(*cap.directions())
    return (cap.value - true) / noise_sigma(cap)


def _assert_plan_once(cap, poses):
    got = canonical_poses(np.column_stack([cap.theta_i, cap.phi_i, cap.theta_o, cap.phi_o]))
    np.testing.assert_allclose(got, poses, atol=1e-9)         # rows in plan order, each pose once
    assert len(np.unique(np.round(got, 6), axis=0)) == len(poses)


@pytest.fixture(scope="module")
def specular_capture(tmp_path_factory):
    path = tmp_path_factory.mktemp("spec") / "s.capture"
    return path, capture_sim("specular", path, seed=0)


def test_specular_capture_matches_the_true_brdf_within_noise(specular_capture):
    path, cap = specular_capture
    assert cap.n == 116
    _assert_plan_once(cap, SPECULAR)
    z = _z_against_truth(cap)
    assert np.abs(z).max() < 6.0                      # within noise everywhere...
    assert 0.5 < np.sqrt(np.mean(z ** 2)) < 1.6       # ...and the noise estimate is honest
    rel = np.abs(cap.value / VirtualFabric("satin").true_brdf(*cap.directions()) - 1)
    assert rel.max() < 0.01
    assert cap.raw.max() < 4095 and cap.raw.max(axis=1).min() > 0.1 * 4095   # bracketed exposures
    assert cap.exposure.max() / cap.exposure.min() > 50
    assert read_capture(path).content_hash() == cap.content_hash()    # the file is what was returned
    assert not journal_path(path).exists()


def test_capture_completes_when_5_percent_of_replies_are_dropped_or_garbled(tmp_path):
    cap = capture_sim("specular", tmp_path / "f.capture", seed=4, fault_rate=0.05, timeout=0.1)
    link = cap.meta["link"]
    assert link["timeouts"] > 0 and link["garbled"] > 0 and link["retries"] >= link["timeouts"]
    _assert_plan_once(cap, SPECULAR)
    assert np.abs(_z_against_truth(cap)).max() < 6.0


def test_capture_over_a_socket_url(tmp_path):
    plan = tmp_path / "few.plan"
    plan.write_text("60 0 30 180\n45 90 45 270\n30 45 60 225\n0 0 45 90\n")
    server = TcpServer(VirtualOGM(SimOptions(speedup=MAX_SPEEDUP, fabric="twill"))).start()
    try:
        cap = run_capture(tmp_path / "t.capture", str(plan), server.url, timeout=0.5)
    finally:
        server.close()
    assert cap.n == 4 and cap.meta["port"] == server.url and cap.meta["sim"]["fabric"] == "twill"
    assert np.abs(_z_against_truth(cap, "twill")).max() < 6.0


def _samples_in(journal) -> int:
    try:
        data = journal.read_bytes()
    except FileNotFoundError:
        return 0
    return sum(1 for line in data.split(b"\n")[:-1] if b'"kind":"sample"' in line)


def test_sigkill_at_random_points_then_resume_loses_and_repeats_nothing(tmp_path, specular_capture):
    out = tmp_path / "k.capture"
    journal = journal_path(out)
    rng = np.random.default_rng()
    first = KESCL + ["capture", "--port", "sim", "--plan", "specular", "-o", str(out),
                     "--sim-speedup", "1000", "--sim-seed", "7"]
    resume = KESCL + ["capture", "--resume", str(out)]
    kills, seen, cmd = 0, 0, first
    for _attempt in range(40):
        if out.exists():
            break
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        cmd = resume
        target = seen + int(rng.integers(5, 30))           # kill after a random number of new samples
        deadline = time.monotonic() + (float(rng.uniform(0.3, 1.0)) if kills == 0 else 60.0)
        while proc.poll() is None and time.monotonic() < deadline and _samples_in(journal) < target:
            time.sleep(0.002)
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
            kills += 1
        proc.wait()
        now = _samples_in(journal) if journal.exists() else (116 if out.exists() else 0)
        assert now >= seen, "a journalled sample was lost"
        seen = now
        if not journal.exists() and not out.exists():
            cmd = first                                    # killed before the journal existed
    assert kills >= 3 and out.exists() and not journal.exists()
    cap = read_capture(out)
    _assert_plan_once(cap, SPECULAR)
    assert cap.meta["sessions"] >= 3
    # Within noise of an uninterrupted capture of the same fabric (different noise seed).
    _, ref = specular_capture
    z = (cap.value - ref.value) / np.hypot(noise_sigma(cap), noise_sigma(ref))
    assert np.abs(z).max() < 6.0


def test_silenced_device_stops_with_a_sentence_and_the_journal_resumes(tmp_path):
    sim = subprocess.Popen(KESCL + ["ogm-sim", "--speedup", "500", "--seed", "2"],
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        port = sim.stdout.readline().strip()
        assert port.startswith("/dev/")                   # a real pseudo-terminal
        out = tmp_path / "q.capture"
        journal = journal_path(out)
        cap_proc = subprocess.Popen(
            KESCL + ["capture", "--port", port, "--plan", "specular", "-o", str(out),
                     "--timeout", "0.2", "--retries", "2"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 60
        while _samples_in(journal) < 20 and cap_proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.005)
        sim.send_signal(signal.SIGSTOP)                   # the device stops answering mid-capture
        _, err = cap_proc.communicate(timeout=60)
        assert cap_proc.returncode == 1
        lines = err.strip().splitlines()
        message = lines[-1]
        assert message.startswith("kescl: error: the OGM on " + port + " did not answer `")
        assert "after 3 tries" in message and "--resume" in message and str(journal) in message
        assert "Traceback" not in err
        kept = _samples_in(journal)
        assert 20 <= kept < 116
        sim.send_signal(signal.SIGCONT)
        done = subprocess.run(KESCL + ["capture", "--resume", str(out)], capture_output=True,
                              text=True, timeout=120)
        assert done.returncode == 0, done.stderr
        assert f"116 samples, {kept} already in the journal" in done.stderr
        assert f"estimated time for {116 - kept} samples" in done.stderr
        cap = read_capture(out)
        _assert_plan_once(cap, SPECULAR)
        assert np.abs(_z_against_truth(cap)).max() < 6.0
    finally:
        sim.send_signal(signal.SIGCONT)
        sim.terminate()
        sim.wait(timeout=10)


def test_ctrl_c_says_what_to_do_next_on_every_path(tmp_path):
    """SIGINT (Ctrl-C) while the capture waits for a silent device, before any journal exists, says
    there is nothing to resume; while measuring, it names the `--resume` command that continues."""
    sim = subprocess.Popen(KESCL + ["ogm-sim", "--speedup", "300"], stdout=subprocess.PIPE,
                           stderr=subprocess.DEVNULL, text=True)
    try:
        port = sim.stdout.readline().strip()
        out = tmp_path / "c.capture"
        journal = journal_path(out)
        sim.send_signal(signal.SIGSTOP)                   # the device is silent: we stay connecting
        proc = subprocess.Popen(KESCL + ["capture", "--port", port, "--plan", "specular", "-o", str(out),
                                         "--timeout", "30"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
        assert proc.stderr.readline().startswith("kescl capture: plan specular: 116 samples")
        time.sleep(0.3)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 130 and not journal.exists() and "Traceback" not in err
        assert err.strip().splitlines()[-1].endswith("nothing was written, so run the same command again "
                                                     "to start.")
        sim.send_signal(signal.SIGCONT)
        proc = subprocess.Popen(KESCL + ["capture", "--port", port, "--plan", "specular", "-o", str(out)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 60
        while _samples_in(journal) < 10 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.005)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 130 and journal.exists() and "Traceback" not in err
        assert f"`kescl capture --resume {out}` continues" in err.strip().splitlines()[-1]
    finally:
        sim.send_signal(signal.SIGCONT)
        sim.terminate()
        sim.wait(timeout=10)


def test_cli_capture_info_and_csv_round_trip(tmp_path):
    plan = tmp_path / "two.plan"
    plan.write_text("45 0 45 180\n45 90 45 270\n")
    runner = CliRunner()
    out = tmp_path / "c.capture"
    r = runner.invoke(main, ["capture", "--port", "sim", "--plan", str(plan), "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert "plan two.plan: 2 samples\n" in r.output and "estimated time for 2 samples: " in r.output
    r = runner.invoke(main, ["info", str(out)])
    assert r.exit_code == 0 and "2 samples" in r.output and "plan:        two.plan" in r.output
    r = runner.invoke(main, ["export-csv", str(out), "-o", str(tmp_path / "c.csv")])
    assert r.exit_code == 0
    r = runner.invoke(main, ["import-csv", str(tmp_path / "c.csv"), "-o", str(tmp_path / "d.capture")])
    assert r.exit_code == 0
    assert read_capture(tmp_path / "d.capture").content_hash() == read_capture(out).content_hash()
    # Refusals are one sentence and a non-zero exit.
    for args, match in [
        (["capture", "--port", "sim", "--plan", str(plan), "-o", str(out)], "already exists"),
        (["capture", "--resume", str(out)], "no journal to resume (the capture is complete)"),
        (["capture", "--port", "sim", "-o", str(tmp_path / "z.capture")], "needs --port, --plan and -o"),
        (["capture", "--resume", str(out), "--sim-seed", "3"], "drop --sim-seed"),
        (["import-csv", str(plan), "-o", str(tmp_path / "e.capture")], "line 1: missing column"),
    ]:
        r = runner.invoke(main, args)
        assert r.exit_code == 1 and match in r.output and "Traceback" not in r.output, (args, r.output)
    journal_path(tmp_path / "j.capture").write_text("x")
    r = runner.invoke(main, ["capture", "--port", "sim", "--plan", str(plan), "-o", str(tmp_path / "j.capture")])
    assert r.exit_code == 1 and "unfinished capture journal" in r.output


def test_torn_and_damaged_journals(tmp_path):
    from kescl.capture.journal import Journal

    path = tmp_path / "x.journal"
    j = Journal.create(path, {"plan": "p"})
    for i in range(3):
        j.append({"kind": "sample", "i": i})
    j.close()
    intact = path.read_bytes()
    with open(path, "ab") as fh:
        fh.write(b'{"kind":"sample","i":3,"f":[0.1')       # killed mid-write
    j = Journal.open(path, check_content=False)     # line mechanics only: no capture content here
    assert [r["i"] for r in j.records] == [0, 1, 2] and path.read_bytes() == intact
    j.append({"kind": "sample", "i": 3})
    j.close()
    assert [r["i"] for r in Journal.open(path, check_content=False).records] == [0, 1, 2, 3]
    lines = path.read_bytes().split(b"\n")
    lines[2] = lines[2].replace(b'"i":1', b'"i":7')
    path.write_bytes(b"\n".join(lines))
    with pytest.raises(KesclError, match="damaged at line 3"):
        Journal.open(path, check_content=False)


@pytest.mark.slow
def test_full_plan_capture_at_the_fastest_speedup(tmp_path):
    started = time.monotonic()
    cap = capture_sim("full", tmp_path / "full.capture", seed=5)
    elapsed = time.monotonic() - started
    print(f"\nfull plan: {cap.n} samples in {elapsed:.1f} s ({cap.n / elapsed:.0f} samples/s)")
    assert cap.n == 33424
    pick = np.random.default_rng(0).choice(cap.n, 2000, replace=False)
    z = _z_against_truth(cap)[pick]
    assert np.abs(z).max() < 6.5
    assert elapsed < 300
