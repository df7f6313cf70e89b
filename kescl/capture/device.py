"""The virtual OGM: a device that speaks formats/ogm-protocol.md and measures a VirtualFabric.

It behaves like the hardware the protocol was written for: it must be homed
first, axes take time to travel (scaled down by ``speedup``), READ takes the
exposure time, the camera has shot and read noise and clips at full scale,
the white plate slides in and out, and a configurable share of replies is
dropped or garbled on the way back. It serves a pseudo-terminal (what a USB
serial adapter looks like) or a TCP socket (pyserial's ``socket://``).
"""

from __future__ import annotations

import math
import os
import select
import socket
import sys
import threading
import time
import tty
from dataclasses import asdict, dataclass

import numpy as np

from kescl.capture import protocol as P
from kescl.capture.fabric import FABRICS, VirtualFabric
from kescl.errors import KesclError
from kescl.geometry import angles_to_dirs

MAX_SPEEDUP = 10000.0


@dataclass(frozen=True)
class SimOptions:
    """What a virtual OGM is set up with (all documented in formats/ogm-protocol.md)."""

    fabric: str = "satin"     # a kescl.capture.fabric.FABRICS preset
    seed: int = 0             # seeds camera noise, fault injection and the power-up axis positions
    noise: float = 1.0        # multiplies shot and read noise; 0 gives exact readings
    fault_rate: float = 0.0   # share of replies dropped or garbled (half each)
    speedup: float = MAX_SPEEDUP  # divides motion, settle, slide and exposure times

    def __post_init__(self):
        if self.fabric not in FABRICS:
            raise KesclError(f"unknown virtual fabric '{self.fabric}'; choose one of {', '.join(FABRICS)}.")
        if not (self.noise >= 0 and 0 <= self.fault_rate < 1 and 1 <= self.speedup <= MAX_SPEEDUP):
            raise KesclError(f"virtual OGM options out of range: noise must be >= 0, fault rate in "
                             f"[0, 1) and speed-up in [1, {MAX_SPEEDUP:g}] (got {asdict(self)}).")

    def to_dict(self) -> dict:
        return asdict(self)


class VirtualOGM:
    """The device's state machine: ``handle(line) -> reply``, ``transmit(reply)`` adds link faults."""

    MAKER, MODEL, FIRMWARE = "KESCL", "VOGM-4", "1.0"
    LIMITS = {"LZ": (0.0, 89.0), "LA": (-180.0, 180.0), "CZ": (-89.0, 89.0), "ST": (-180.0, 180.0)}
    SPEEDS = {"LZ": 12.0, "LA": 20.0, "CZ": 12.0, "ST": 30.0}   # degrees per second, real time
    SETTLE_S = 0.25           # vibration settling after each move
    SLIDE_S = 2.0             # white plate in or out
    READOUT_S = 0.05          # sensor readout after the exposure
    EXPOSURE_MS = (0.01, 30000.0)
    FULL_SCALE = 4095.0       # 12-bit sensor, DN
    E_PER_DN = 5.0            # electrons per DN (sets shot noise)
    READ_NOISE_DN = 2.5
    ROI_PIXELS = 400          # a 20 x 20 pixel region of interest
    WHITE_REFLECTANCE = 0.99
    WHITE_PLATE = "VWR-99-001"
    # DN per ms per unit BRDF (1/sr) at normal incidence, per channel: the
    # metal-halide lamp's colour times the camera's channel response.
    RESPONSE = 3800.0 * np.array([1.00, 0.93, 0.78])

    def __init__(self, options: SimOptions = SimOptions(), session: int = 0):
        self.options = options
        self.fabric = VirtualFabric(options.fabric)
        # A resumed capture (session > 0) meets a device with fresh noise and faults: replaying the
        # first session's fault stream would fail every resume at the same move.
        stream = [options.seed] if session == 0 else [options.seed, 1000 + session]
        self._noise_rng = np.random.default_rng([*stream, 1])
        self._fault_rng = np.random.default_rng([*stream, 2])
        lo = np.array([self.LIMITS[a][0] for a in P.AXES])
        hi = np.array([self.LIMITS[a][1] for a in P.AXES])
        start = np.round(np.random.default_rng([options.seed, 3]).uniform(lo, hi), 3)
        self._lo, self._hi = lo, hi
        self._from = self._to = start     # motion runs from _from to _to over [_t0, _t1 - settle]
        self._t0 = self._t1 = 0.0
        self._homed = False
        self._homing_until = None
        self._white_in = False
        self._slide_until = 0.0
        self._exposure_ms = 10.0
        self._last = (None, None, None)   # (seq, command body, reply) for replaying retried commands
        self.replies = self.dropped = self.garbled = 0
        self.silent = False               # tests flip this to make the device stop answering

    # --- timing and state -------------------------------------------------------------

    def _scaled(self, seconds: float) -> float:
        return seconds / self.options.speedup

    def _now(self) -> float:
        return time.monotonic()

    def _position(self, now: float) -> np.ndarray:
        span = self._t1 - self._t0 - self._scaled(self.SETTLE_S)
        if now >= self._t1 or span <= 0:
            return self._to
        frac = min(max((now - self._t0) / span, 0.0), 1.0)
        return np.round(self._from + frac * (self._to - self._from), 3)

    def _busy_for(self, now: float) -> float:
        return max(self._t1 - now, self._slide_until - now, 0.0)

    def _is_homed(self, now: float) -> bool:
        if self._homing_until is not None and now >= self._homing_until:
            self._homed, self._homing_until = True, None
        return self._homed

    def _start_move(self, target: np.ndarray, now: float) -> float:
        here = self._position(now)
        speeds = np.array([self.SPEEDS[a] for a in P.AXES])
        seconds = float(P.travel_time(here, target, speeds, self.SETTLE_S))
        self._from, self._to = here, target
        self._t0, self._t1 = now, now + self._scaled(seconds)
        return self._t1 - now

    # --- the camera ---------------------------------------------------------------------

    def _signal_rate(self, pos: np.ndarray) -> np.ndarray:
        """Noise-free DN per ms in the ROI for the current geometry (white plate or fabric)."""
        ti, pi_, to, po = P.axes_to_fabric(*pos)
        if self._white_in:
            f = np.full(3, self.WHITE_REFLECTANCE / math.pi)   # a Lambertian standard
        else:
            wi, wo = angles_to_dirs(*(np.radians(np.atleast_1d(a)) for a in (ti, pi_, to, po)))
            f = self.fabric.true_brdf(wi, wo)[0]
        return self.RESPONSE * math.cos(math.radians(float(ti))) * f

    def _shoot(self, exposure_ms: float, pos: np.ndarray):
        """(means, spreads, saturated) of one exposure over the ROI pixels."""
        mean = self._signal_rate(pos) * exposure_ms                       # (3,) DN
        sigma = self.options.noise * np.sqrt(mean / self.E_PER_DN + self.READ_NOISE_DN ** 2)
        pixels = mean + sigma * self._noise_rng.standard_normal((self.ROI_PIXELS, 3))
        saturated = bool((pixels >= self.FULL_SCALE).any())
        pixels = np.clip(pixels, 0.0, self.FULL_SCALE)
        spread = pixels.std(axis=0, ddof=1) if self.ROI_PIXELS > 1 else np.zeros(3)
        return pixels.mean(axis=0), spread, saturated

    # --- protocol -------------------------------------------------------------------------

    def handle(self, line: bytes) -> bytes:
        """The reply frame for one received line (before link faults)."""
        if len(line) > P.MAX_LINE:
            return P.encode(0, "ERR", f"{P.E_FRAME:02d}", "line too long")
        try:
            seq, fields = P.decode(line)
        except P.FrameError as exc:
            head = line.split(b" ", 1)[0]
            seq = int(head) if head.isdigit() else 0
            return P.encode(seq, "ERR", f"{P.E_CHECKSUM:02d}", str(exc))
        body = " ".join(fields)
        if self._last[0] == seq and self._last[1] == body:
            return self._last[2]                          # a retry: same answer, not a second action
        try:
            reply = P.encode(seq, "OK", *self._execute(fields))
        except _DeviceError as exc:
            reply = P.encode(seq, "ERR", f"{exc.code:02d}", exc.text)
        self._last = (seq, body, reply)
        return reply

    def transmit(self, reply: bytes) -> bytes | None:
        """Apply the link's faults to a reply: None when it is dropped, one changed byte when garbled."""
        self.replies += 1
        if self.silent:
            return None
        if self.options.fault_rate and self._fault_rng.random() < self.options.fault_rate:
            if self._fault_rng.random() < 0.5:
                self.dropped += 1
                return None
            self.garbled += 1
            buf = bytearray(reply)
            k = int(self._fault_rng.integers(0, len(buf) - 1))   # never the terminator
            buf[k] = ord("#") if buf[k] != ord("#") else ord("~")
            return bytes(buf)
        return reply

    def _execute(self, fields: list[str]) -> list[str]:
        if not fields:
            raise _DeviceError(P.E_UNKNOWN, "empty command")
        verb, args = fields[0].upper(), fields[1:]
        handler = self._COMMANDS.get(verb)
        if handler is None:
            raise _DeviceError(P.E_UNKNOWN, f"unknown command {verb}")
        return handler(self, args, self._now())

    def _args(self, args, n):
        if len(args) != n:
            raise _DeviceError(P.E_ARGS, f"expected {n} argument(s), got {len(args)}")
        try:
            return [float(a) for a in args]
        except ValueError:
            raise _DeviceError(P.E_ARGS, "arguments must be numbers") from None

    def _require_idle_homed(self, now):
        if self._busy_for(now) > 0:
            raise _DeviceError(P.E_BUSY, "motion in progress")
        if not self._is_homed(now):
            raise _DeviceError(P.E_NOT_HOMED, "send HOME first")

    def _cmd_idn(self, args, now):
        return [self.MAKER, self.MODEL, f"SIM{self.options.seed:04d}", self.FIRMWARE,
                str(P.PROTOCOL_VERSION)]

    def _cmd_sim(self, args, now):
        return [f"{k}={v}" for k, v in self.options.to_dict().items()]

    def _cmd_home(self, args, now):
        if self._busy_for(now) > 0:
            raise _DeviceError(P.E_BUSY, "motion in progress")
        eta = self._start_move(np.zeros(4), now)
        self._homed, self._homing_until = False, self._t1
        return [f"{eta:.4f}"]

    def _move_to(self, target, now):
        self._require_idle_homed(now)
        target = np.round(np.asarray(target, dtype=np.float64), 3)
        out = (target < self._lo) | (target > self._hi)
        if out.any():
            k = int(np.argmax(out))
            raise _DeviceError(P.E_RANGE, f"{P.AXES[k]} {target[k]:.3f} outside "
                                          f"{self._lo[k]:g}..{self._hi[k]:g}")
        return [f"{self._start_move(target, now):.4f}"]

    def _cmd_move(self, args, now):
        if len(args) != 2 or args[0].upper() not in P.AXES:
            raise _DeviceError(P.E_ARGS, f"MOVE <{'|'.join(P.AXES)}> <degrees>")
        (deg,) = self._args(args[1:], 1)
        target = self._position(now).copy()
        target[P.AXES.index(args[0].upper())] = deg
        return self._move_to(target, now)

    def _cmd_mova(self, args, now):
        return self._move_to(self._args(args, 4), now)

    def _cmd_stop(self, args, now):
        here = self._position(now)
        self._from = self._to = here
        self._t0 = self._t1 = now
        self._homing_until = None
        return []

    def _cmd_stat(self, args, now):
        busy = self._busy_for(now)
        return (["BUSY" if busy > 0 else "IDLE", f"{busy:.4f}",
                 "HOMED" if self._is_homed(now) else "UNHOMED", "IN" if self._white_in else "OUT"]
                + [P.fmt_angle(a) for a in self._position(now)])

    def _cmd_pos(self, args, now):
        return [P.fmt_angle(a) for a in self._position(now)]

    def _cmd_lim(self, args, now):
        return ([f"{v:g}" for a in P.AXES for v in self.LIMITS[a]]
                + [f"{v:g}" for v in self.EXPOSURE_MS] + [f"{self.FULL_SCALE:g}"])

    def _cmd_spd(self, args, now):
        s = self.options.speedup
        return ([f"{self.SPEEDS[a] * s:g}" for a in P.AXES]
                + [f"{self._scaled(self.SETTLE_S):g}", f"{self._scaled(self.SLIDE_S):g}"])

    def _set_exposure(self, args):
        (ms,) = self._args(args, 1)
        lo, hi = self.EXPOSURE_MS
        if not lo <= ms <= hi:
            raise _DeviceError(P.E_RANGE, f"exposure {ms:g} ms outside {lo:g}..{hi:g}")
        self._exposure_ms = round(ms, 3)

    def _cmd_exp(self, args, now):
        self._set_exposure(args)
        return [f"{self._exposure_ms:.3f}"]

    def _cmd_exp_query(self, args, now):
        return [f"{self._exposure_ms:.3f}"]

    def _cmd_read(self, args, now):
        self._require_idle_homed(now)
        if args:
            self._set_exposure(args)
        mean, spread, sat = self._shoot(self._exposure_ms, self._position(now))
        time.sleep(self._scaled(self._exposure_ms / 1000.0 + self.READOUT_S))
        return ([f"{self._exposure_ms:.3f}", str(self.ROI_PIXELS)]
                + [f"{v:.3f}" for v in mean] + [f"{v:.3f}" for v in spread] + [str(int(sat))])

    def _cmd_wref(self, args, now):
        if len(args) != 1 or args[0].upper() not in ("IN", "OUT"):
            raise _DeviceError(P.E_ARGS, "WREF IN|OUT")
        self._require_idle_homed(now)
        want = args[0].upper() == "IN"
        eta = 0.0
        if want != self._white_in:
            self._white_in = want
            eta = self._scaled(self.SLIDE_S)
            self._slide_until = now + eta
        return [f"{eta:.4f}"]

    def _cmd_wref_query(self, args, now):
        return ["IN" if self._white_in else "OUT", f"{self.WHITE_REFLECTANCE:g}", self.WHITE_PLATE]

    _COMMANDS = {
        "IDN?": _cmd_idn, "SIM?": _cmd_sim, "HOME": _cmd_home, "MOVE": _cmd_move, "MOVA": _cmd_mova,
        "STOP": _cmd_stop, "STAT?": _cmd_stat, "POS?": _cmd_pos, "LIM?": _cmd_lim, "SPD?": _cmd_spd,
        "EXP": _cmd_exp, "EXP?": _cmd_exp_query, "READ": _cmd_read, "WREF": _cmd_wref,
        "WREF?": _cmd_wref_query,
    }


class _DeviceError(Exception):
    def __init__(self, code: int, text: str):
        super().__init__(text)
        self.code, self.text = code, text


# --- transports ---------------------------------------------------------------------------

def _serve(device: VirtualOGM, recv, send, stop: threading.Event, wait_readable) -> None:
    """Read lines with ``recv``, answer each with ``send``, until EOF or ``stop`` is set."""
    buf = b""
    while not stop.is_set():
        if not wait_readable(0.2):
            continue
        chunk = recv()
        if not chunk:
            return
        buf += chunk
        while b"\n" in buf:
            line, buf = buf.split(b"\n", 1)
            if not line.strip():
                continue
            out = device.transmit(device.handle(line))
            if out is not None:
                send(out)
        if len(buf) > P.MAX_LINE:              # no terminator in sight: answer and resynchronise
            out = device.transmit(device.handle(buf))
            buf = b""
            if out is not None:
                send(out)


def _fd_readable(fd):
    return lambda timeout: bool(select.select([fd], [], [], timeout)[0])


class _Server:
    """Serve a VirtualOGM from a daemon thread (``start``) or the calling thread (``serve_forever``)."""

    def __init__(self, device: VirtualOGM):
        self.device = device
        self._stop = threading.Event()
        self._thread = None

    def serve_forever(self) -> None:
        raise NotImplementedError

    def _release(self) -> None:
        raise NotImplementedError

    def start(self):
        self._thread = threading.Thread(target=self.serve_forever, name=type(self).__name__, daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._release()


class PtyServer(_Server):
    """A virtual OGM on a pseudo-terminal; ``path`` is what a client opens."""

    def __init__(self, device: VirtualOGM):
        super().__init__(device)
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)                 # no echo, no line editing: a plain byte pipe
        self.path = os.ttyname(self._slave)     # keep the slave open so reconnecting works

    def serve_forever(self) -> None:
        def recv():
            try:
                return os.read(self._master, 4096)
            except OSError:
                return b""

        def send(data):
            os.write(self._master, data)

        try:
            _serve(self.device, recv, send, self._stop, _fd_readable(self._master))
        except Exception as exc:  # noqa: BLE001  a dying device thread says why
            print(f"kescl ogm-sim: device stopped: {exc!r}", file=sys.stderr)

    def _release(self) -> None:
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass


class TcpServer(_Server):
    """A virtual OGM on a TCP port: connect with pyserial's ``socket://HOST:PORT``."""

    def __init__(self, device: VirtualOGM, host: str = "127.0.0.1", port: int = 0):
        super().__init__(device)
        self._sock = socket.create_server((host, port))
        self.address = self._sock.getsockname()[:2]
        self.url = f"socket://{self.address[0]}:{self.address[1]}"

    def serve_forever(self) -> None:
        while not self._stop.is_set():
            if not select.select([self._sock], [], [], 0.2)[0]:
                continue
            conn, _ = self._sock.accept()
            with conn:
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                try:
                    _serve(self.device, lambda: conn.recv(4096), conn.sendall, self._stop,
                           _fd_readable(conn.fileno()))
                except OSError:
                    pass                        # the client went away; wait for the next one

    def _release(self) -> None:
        self._sock.close()
