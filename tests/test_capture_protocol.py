"""The OGM wire protocol and the virtual OGM, spoken over a real pseudo-terminal and socket://."""

from __future__ import annotations

import time

import numpy as np
import pytest

from kescl.capture import protocol as P
from kescl.capture.device import PtyServer, SimOptions, TcpServer, VirtualOGM
from kescl.capture.link import Link, LinkError
from kescl.capture.plans import canonical_poses, full_plan, specular_plan
from kescl.errors import KesclError


def test_frames_round_trip_and_every_single_byte_change_is_caught():
    frame = P.encode(42, "OK", "IDLE", "0.0000", "12.500")
    assert frame.endswith(b"\n") and P.decode(frame) == (42, ["OK", "IDLE", "0.0000", "12.500"])
    for k in range(len(frame) - 1):
        for replacement in (b"#", b"0", b"Z"):
            garbled = frame[:k] + replacement + frame[k + 1:]
            if garbled == frame:
                continue
            with pytest.raises(P.FrameError):
                P.decode(garbled)


@pytest.mark.parametrize("poses", [specular_plan(), full_plan(reduced=True)], ids=["specular", "full"])
def test_axis_mapping_round_trips_the_plans(poses):
    poses = canonical_poses(poses)
    axes = np.column_stack(P.fabric_to_axes(*poses.T))
    lo = np.array([v[0] for v in VirtualOGM.LIMITS.values()])
    hi = np.array([v[1] for v in VirtualOGM.LIMITS.values()])
    assert np.all((axes >= lo) & (axes <= hi))
    back = canonical_poses(np.column_stack(P.axes_to_fabric(*axes.T)))
    np.testing.assert_allclose(back, poses, atol=1e-9)


@pytest.fixture
def pty_device():
    # speed-up 100: a 45 degree move lasts ~40 ms, long enough to be seen busy
    device = VirtualOGM(SimOptions(speedup=100, seed=3))
    server = PtyServer(device).start()
    link = Link(server.path, timeout=0.5, retries=1)
    yield device, link
    link.close()
    server.close()


def _wait_idle(link):
    for _ in range(2000):
        if link.ask("STAT?")[0] == "IDLE":
            return
        time.sleep(0.002)
    raise AssertionError("device stayed busy")


def test_device_over_a_pty_behaves_like_hardware(pty_device):
    device, link = pty_device
    assert link.ask("IDN?") == ["KESCL", "VOGM-4", "SIM0003", "1.0", str(P.PROTOCOL_VERSION)]
    with pytest.raises(LinkError, match="error 05 not homed"):
        link.ask("MOVA", 10, 0, 0, 0)
    assert float(link.ask("HOME")[0]) > 0
    _wait_idle(link)
    assert link.ask("STAT?")[2] == "HOMED"
    with pytest.raises(LinkError, match="error 03 out of range .*LZ 95.000"):
        link.ask("MOVA", 95, 0, 0, 0)
    with pytest.raises(LinkError, match="error 01 unknown command"):
        link.ask("FLY")
    link.ask("MOVA", 45, 0, -45, 0)
    with pytest.raises(LinkError, match="error 04 busy"):    # a long move is still running
        link.ask("HOME")
    _wait_idle(link)
    assert link.ask("POS?") == ["45.000", "0.000", "-45.000", "0.000"]
    exposure, npix, *rest = link.ask("READ", "0.2")
    assert (exposure, npix) == ("0.200", "400") and rest[-1] == "0"
    assert link.ask("READ", "3000")[-1] == "1"           # the camera saturates at long exposures
    link.ask("WREF", "IN")
    _wait_idle(link)
    state, reflectance, _plate = link.ask("WREF?")
    assert state == "IN" and float(reflectance) == 0.99


def test_device_answers_a_retried_sequence_number_from_its_cache():
    # slow motion (about a second of homing): the second HOME must find the axes still busy
    # however loaded the machine is (at 10000x the move ends within a millisecond)
    device = VirtualOGM(SimOptions(speedup=10))
    home = device.handle(P.encode(1, "HOME"))
    assert device.handle(P.encode(1, "HOME")) == home          # same seq: replayed, not re-run
    assert P.decode(device.handle(P.encode(2, "HOME")))[1][:2] == ["ERR", "04"]   # new seq: busy
    seq, reply = P.decode(device.handle(b"7 IDN?*0000\n"))
    assert (seq, reply[:2]) == (7, ["ERR", f"{P.E_CHECKSUM:02d}"])


def test_link_survives_a_faulty_line_and_gives_up_on_a_silent_one():
    device = VirtualOGM(SimOptions(speedup=10000, fault_rate=0.3, seed=1))
    server = PtyServer(device).start()
    try:
        with Link(server.path, timeout=0.05, retries=8) as link:
            for _ in range(60):
                assert link.ask("IDN?")[1] == "VOGM-4"
            assert device.dropped > 0 and device.garbled > 0
            assert link.stats["timeouts"] >= device.dropped and link.stats["garbled"] > 0
            device.silent = True
            with pytest.raises(LinkError, match=rf"the OGM on {server.path} did not answer `POS\?` "
                                                r"after 9 tries \(last: no reply\)"):
                link.ask("POS?")
    finally:
        server.close()


def test_socket_url_transport():
    server = TcpServer(VirtualOGM(SimOptions(speedup=10000))).start()
    try:
        with Link(server.url, timeout=0.5) as link:
            assert link.ask("IDN?")[0] == "KESCL"
            assert len(link.ask("LIM?")) == 11
    finally:
        server.close()


def test_opening_a_missing_port_is_one_sentence():
    with pytest.raises(KesclError, match=r"cannot open the OGM port /dev/nonexistent-ogm .*--port sim"):
        Link("/dev/nonexistent-ogm")


def test_specs_name_every_command_error_code_column_and_option():
    from pathlib import Path

    from kescl.capture import file as capture_file

    formats = Path(__file__).parent.parent / "formats"
    protocol = (formats / "ogm-protocol.md").read_text()
    for verb in VirtualOGM._COMMANDS:
        assert f"`{verb}" in protocol, verb
    for code, text in P.ERROR_TEXT.items():
        assert f"| {code:02d} | {text}" in protocol, code
    for option in SimOptions().to_dict():
        assert f"`--{option.replace('_', '-')}`" in protocol, option
    capture = (formats / "capture.md").read_text()
    for column in capture_file.COLUMNS_MEASURED:
        assert column in capture, column
