"""The OGM wire protocol: framing, error codes and the device's axis geometry.

formats/ogm-protocol.md is the specification; this module is its one
implementation, shared by the driver (kescl.capture.link) and the virtual
device (kescl.capture.device). A frame is one ASCII line

    <seq> <VERB or OK/ERR> <fields...>*<CRC>\\n

where CRC is CRC-16/CCITT-FALSE of everything before the '*', as four
upper-case hex digits. Replies echo the command's sequence number, so a late
reply to an earlier try can never be taken for the answer to this one.
"""

from __future__ import annotations

import binascii

import numpy as np

PROTOCOL_VERSION = 1
BAUD = 115200
MAX_LINE = 160            # bytes, terminator included; longer lines are refused (E07)
SEQ_MODULUS = 10000       # sequence numbers run 0..9999 and wrap

# Axis names in MOVA order: light zenith, light azimuth, camera zenith, stage rotation.
AXES = ("LZ", "LA", "CZ", "ST")

# Error codes (ERR <code> <text>). RETRYABLE ones mean "send the same command again".
E_UNKNOWN, E_ARGS, E_RANGE, E_BUSY, E_NOT_HOMED, E_CHECKSUM, E_FRAME, E_FAULT = (
    1, 2, 3, 4, 5, 6, 7, 8)
ERROR_TEXT = {
    E_UNKNOWN: "unknown command",
    E_ARGS: "bad arguments",
    E_RANGE: "out of range",
    E_BUSY: "busy",
    E_NOT_HOMED: "not homed",
    E_CHECKSUM: "checksum mismatch",
    E_FRAME: "malformed frame",
    E_FAULT: "hardware fault",
}
RETRYABLE = frozenset({E_CHECKSUM, E_FRAME})


class FrameError(ValueError):
    """A line that is not a valid frame (bad checksum, no checksum, no sequence number)."""


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF); binascii.crc_hqx computes exactly this."""
    return binascii.crc_hqx(data, 0xFFFF)


def seal(body: bytes) -> bytes:
    """``body*CRC\\n``: the checksummed line of the wire protocol and of the capture journal."""
    return body + b"*%04X\n" % crc16(body)


def unseal(line: bytes) -> bytes:
    """The body of a sealed line (its terminator stripped); FrameError if the checksum is absent or wrong."""
    body, star, crc = line.rstrip(b"\r\n").rpartition(b"*")
    if not star or len(crc) != 4:
        raise FrameError("no checksum")
    try:
        ok = int(crc, 16) == crc16(body)
    except ValueError:
        ok = False
    if not ok:
        raise FrameError("checksum mismatch")
    return body


def encode(seq: int, *fields) -> bytes:
    """One frame: the fields joined by spaces, the checksum, the terminator."""
    return seal(" ".join([str(seq)] + [str(f) for f in fields]).encode("ascii"))


def decode(line: bytes) -> tuple[int, list[str]]:
    """(seq, fields) of one frame, terminator stripped; FrameError if it is garbled."""
    body = unseal(line)
    try:
        parts = body.decode("ascii").split()
        return int(parts[0]), parts[1:]
    except (UnicodeDecodeError, ValueError, IndexError):
        raise FrameError("no sequence number") from None


def fmt_angle(deg: float) -> str:
    """Angles travel with three decimals (the device's 0.001 degree resolution)."""
    return f"{deg:.3f}"


# --- geometry: the four axes <-> (theta_i, phi_i, theta_o, phi_o) in the fabric frame ----
#
# Lab frame: z up through the stage centre, the camera arm swings in the x-z
# plane (CZ > 0 toward +x), the light arm has zenith LZ and azimuth LA from +x.
# The stage turns the fabric by ST counter-clockwise about z, so a lab azimuth
# a is fabric azimuth a - ST. All in degrees, as on the wire.

def axes_to_fabric(lz, la, cz, st):
    """Fabric-frame (theta_i, phi_i, theta_o, phi_o) in degrees, phi in [0, 360), from axis positions."""
    lz, la, cz, st = (np.asarray(a, dtype=np.float64) for a in (lz, la, cz, st))
    phi_i = np.mod(la - st, 360.0)
    phi_o = np.mod(np.where(cz >= 0, 0.0, 180.0) - st, 360.0)
    return lz, phi_i, np.abs(cz), phi_o


def _wrap180(a):
    """Angle in degrees folded into [-180, 180)."""
    return np.mod(np.asarray(a, dtype=np.float64) + 180.0, 360.0) - 180.0


def fabric_to_axes(theta_i, phi_i, theta_o, phi_o):
    """Axis positions (LZ, LA, CZ, ST) in degrees that realise fabric-frame poses.

    The camera sees fabric azimuth phi_o either with CZ >= 0 and ST = -phi_o or
    with CZ < 0 and ST = 180 - phi_o; we take the one with ST in [-90, 90), so a
    stage position serves both halves of a camera sweep. LA = phi_i + ST. A
    camera at the zenith (theta_o = 0) keeps ST = 0 and a light at the zenith
    keeps LA = ST: their azimuths mean nothing there.
    """
    theta_i, phi_i, theta_o, phi_o = np.broadcast_arrays(
        *(np.asarray(a, dtype=np.float64) for a in (theta_i, phi_i, theta_o, phi_o)))
    st = _wrap180(-phi_o)
    flip = (st < -90.0) | (st >= 90.0)
    st = np.where(flip, _wrap180(st + 180.0), st)
    cz = np.where(flip, -theta_o, theta_o)
    st = np.where(theta_o == 0.0, 0.0, st)
    la = _wrap180(np.where(theta_i == 0.0, 0.0, phi_i) + st)
    return theta_i.copy(), la, cz, st


def travel_time(a, b, speeds, settle):
    """Seconds to move from axis positions a to b (..., 4): axes move together, then settle."""
    d = np.abs(np.asarray(b, dtype=np.float64) - np.asarray(a, dtype=np.float64))
    t = (d / np.asarray(speeds, dtype=np.float64)).max(axis=-1)
    return t + np.where(t > 0, settle, 0.0)

