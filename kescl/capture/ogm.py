"""The OGM as the plan runner sees it: identify, home, move and wait, white plate, bracketed readings.

The device's vocabulary over a :class:`~kescl.capture.link.Link` (its protocol
in formats/ogm-protocol.md), kept apart from the plans that use it
(:mod:`kescl.capture.runner`), as devices and plans are in ophyd.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass

import numpy as np

from kescl.capture import protocol as P
from kescl.capture.link import Link, LinkError
from kescl.errors import KesclError

TARGET_LEVEL = 0.5        # aim each exposure at this fraction of full scale
LOW_LEVEL = 0.1           # below this a reading is retaken longer (if the exposure range allows)
MAX_SHOTS = 8
POSITION_TOLERANCE = 0.0015  # degrees: the device reports positions to 0.001


@dataclass
class Reading:
    exposure_ms: float
    mean: np.ndarray       # (3,) DN
    spread: np.ndarray     # (3,) DN
    saturated: bool

    @property
    def rate(self) -> np.ndarray:
        return self.mean / self.exposure_ms


class Ogm:
    """Device-level operations over a Link: identify, home, move and wait, bracketed readings."""

    def __init__(self, link: Link):
        self.link = link
        maker, model, serial, firmware, proto = link.ask("IDN?")[:5]
        if proto != str(P.PROTOCOL_VERSION):
            raise KesclError(f"the OGM on {link.port} speaks protocol version {proto}; this kescl "
                             f"speaks version {P.PROTOCOL_VERSION}.")
        self.identity = {"maker": maker, "model": model, "serial": serial, "firmware": firmware,
                         "protocol": int(proto)}
        try:
            self.sim = dict(kv.split("=", 1) for kv in link.ask("SIM?"))
        except LinkError as exc:
            if exc.code != P.E_UNKNOWN:
                raise
            self.sim = None                      # real hardware: SIM? is an unknown command
        lim = [float(v) for v in link.ask("LIM?")]
        self.limits = np.array(lim[:8]).reshape(4, 2)
        self.exposure_range = (lim[8], lim[9])
        self.full_scale = lim[10]
        spd = [float(v) for v in link.ask("SPD?")]
        self.speeds = np.array(spd[:4])
        self.settle_s, self.slide_s = spd[4], spd[5]
        _, reflectance, plate = link.ask("WREF?")[:3]
        self.white_reflectance, self.white_plate = float(reflectance), plate
        self.position = np.zeros(4)
        self.roi_pixels = None

    def status(self):
        state, remaining, homed, white, *pos = self.link.ask("STAT?")
        self.position = np.array([float(v) for v in pos])
        return state == "BUSY", float(remaining), homed == "HOMED", white == "IN"

    def wait_idle(self, eta: float, what: str) -> None:
        """Sleep through a motion the device said takes ``eta`` seconds, then poll until idle."""
        give_up = time.monotonic() + 3.0 * eta + 10.0
        wait = eta
        while True:
            if wait > 1e-4:
                time.sleep(wait)
            busy, remaining, _, _ = self.status()
            if not busy:
                return
            if time.monotonic() > give_up:
                raise LinkError(f"the OGM on {self.link.port} was still busy {3 * eta + 10:.0f} s after "
                                f"`{what}`.", what)
            wait = min(max(remaining, 1e-3), 0.5)

    def ensure_homed(self) -> None:
        busy, remaining, homed, _ = self.status()
        if busy:
            self.wait_idle(remaining, "STAT?")
        if not homed:
            self.wait_idle(float(self.link.ask("HOME")[0]), "HOME")

    def move(self, target: np.ndarray) -> np.ndarray:
        """Move all axes to ``target`` (degrees), wait, and return the positions the device reports."""
        args = [P.fmt_angle(a) for a in target]
        self.wait_idle(float(self.link.ask("MOVA", *args)[0]), "MOVA " + " ".join(args))
        if np.abs(self.position - target).max() > POSITION_TOLERANCE:
            raise KesclError(f"the OGM on {self.link.port} stopped at {self.position.tolist()} instead of "
                             f"{np.round(target, 3).tolist()}; check the axes for an obstruction.")
        return self.position

    def white(self, inside: bool) -> None:
        self.wait_idle(float(self.link.ask("WREF", "IN" if inside else "OUT")[0]), "WREF")

    def read(self, exposure_ms: float) -> Reading:
        f = self.link.ask("READ", f"{exposure_ms:.3f}", extra_timeout=exposure_ms / 1000.0)
        self.roi_pixels = int(f[1])
        return Reading(float(f[0]), np.array(f[2:5], dtype=float), np.array(f[5:8], dtype=float),
                       f[8] == "1")

    def bracketed_read(self, rate_hint: float) -> Reading:
        """An unsaturated reading near TARGET_LEVEL of full scale, starting from a guessed signal rate."""
        lo, hi = self.exposure_range
        target = TARGET_LEVEL * self.full_scale
        exposure = float(np.clip(target / max(rate_hint, 1e-9), lo, hi))
        best = None
        for _ in range(MAX_SHOTS):
            r = self.read(exposure)
            if r.saturated:
                if r.exposure_ms <= lo:
                    raise KesclError(f"the camera on the OGM at {self.link.port} saturates even at its "
                                     f"shortest exposure ({lo:g} ms); dim the lamp.")
                exposure = max(lo, r.exposure_ms / 8.0)
                continue
            best = r
            peak = r.mean.max()
            better = float(np.clip(target * r.exposure_ms / max(peak, 1.0), lo, hi))
            if peak < LOW_LEVEL * self.full_scale and better > 1.5 * r.exposure_ms:
                exposure = better                 # too dark for a good signal-to-noise ratio
                continue
            return r
        if best is None:
            raise KesclError(f"the camera on the OGM at {self.link.port} stayed saturated through "
                             f"{MAX_SHOTS} exposures; dim the lamp.")
        return best


@contextlib.contextmanager
def connect(port: str, sim, timeout: float, retries: int, session: int = 0):
    """A Link to ``port``; ``sim`` starts a virtual OGM on a pty in a thread of this process.

    A thread (not a child process) so that killing the capture kills its
    device with it and a resumed run starts a fresh one; ``session`` (how many
    runs came before) gives that fresh device its own noise and fault streams.
    """
    server = None
    if port == "sim":
        from kescl.capture.device import PtyServer, SimOptions, VirtualOGM
        server = PtyServer(VirtualOGM(sim or SimOptions(), session=session)).start()
        path = server.path
    else:
        path = port
    try:
        link = Link(path, timeout=timeout, retries=retries,
                    label=f"sim ({path})" if server else port)
        try:
            yield link
        finally:
            link.close()
    finally:
        if server is not None:
            server.close()
