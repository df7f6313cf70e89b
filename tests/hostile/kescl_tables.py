"""Generators for the table formats and USD scenes: MERL .binary, MoonRay's anisotropic .bsdf,
EXR tables and environment maps, RGL tensor files, and scenes for `kescl bake`.

Valid files are laid out from formats/merl.md, merl-aniso.md, exr-table.md,
rgl.md and usd-material.md (byte layouts, header attributes, field tables),
not from kescl's code; the EXR files are written with the OpenEXR binding
and the scenes as USDA text.
"""

from __future__ import annotations

import json
import math
import os
import struct
import tempfile
from pathlib import Path

import numpy as np

from hostile import Case, generator
from hostile.kescl_formats import GGX, HUGE, file_shapes

# --- shared ----------------------------------------------------------------------------------


def table_commands(name: str, convert_to: str, *convert_flags: str) -> list[list[str]]:
    """Every command that reads a table file: info, convert, render and import-brdf."""
    src = "{" + name + "}"
    return [["info", src], ["convert", src, "{" + convert_to + "}", *convert_flags],
            ["render", src, "-o", "{r.png}", "--width", "8", "--spp", "1"],
            ["import-brdf", src, "-o", "{out.capture}"]]


def damaged_bytes(data: bytes, sized: bool = True) -> dict[str, bytes]:
    """Cuts and flips that every binary reader must refuse (a byte too many only where the
    header fixes the size: an EXR reader ignores what follows the last chunk)."""
    out = {"empty file": b"", "3 bytes": data[:3], "truncated by one byte": data[:-1],
           "cut in half": data[: len(data) // 2], "random bytes": bytes(range(256)) * 8}
    if sized:
        out["one byte too many"] = data + b"\0"
    return out


# --- MERL .binary (formats/merl.md) -----------------------------------------------------------

MERL_SCALES = (1.0 / 1500.0, 1.15 / 1500.0, 1.66 / 1500.0)
MERL_SMALL = (4, 4, 8)        # a non-standard shape (fast controls); the spec's is 90 x 90 x 180


def merl_bytes(dims, planes: np.ndarray | None = None, header=None) -> bytes:
    """Three little-endian int32 dimensions, then the R, G and B float64 planes (C order)."""
    if planes is None:   # 0.2 1/sr everywhere: v = f / s_c, float32-exact for convert
        planes = np.stack([np.full(dims, 300.0), np.full(dims, 261.0), np.full(dims, 180.0)])
    head = struct.pack("<3i", *(header if header is not None else dims))
    return head + np.ascontiguousarray(planes, dtype="<f8").tobytes()


MERL_COMMANDS = table_commands("t.binary", "out.exr")


@generator("MERL .binary")
def merl_cases() -> list[Case]:
    cases = []

    def case(name, data=None, valid=False, commands=None, **kw):
        files = {"t.binary": data} if data is not None else {}
        cases.append(Case("MERL .binary", name, commands or MERL_COMMANDS, files={**files, **kw.pop("files", {})},
                          subject="t.binary", valid=valid, **kw))

    good = merl_bytes(MERL_SMALL)
    case("valid non-standard 4 x 4 x 8", good, valid=True, commands=[MERL_COMMANDS[0], MERL_COMMANDS[3],
         ["convert", "{t.binary}", "{out.exr}", "--allow-rounding"]])
    planes = np.stack([np.full(MERL_SMALL, v) for v in (300.0, 261.0, 180.0)])
    planes[:, :, 2:] = -1.0                          # the below-horizon marker (θd ≥ 45°)
    case("valid with below-horizon cells", merl_bytes(MERL_SMALL, planes), valid=True,
         commands=[MERL_COMMANDS[0], MERL_COMMANDS[3]])
    case("valid standard 90 x 90 x 180", merl_bytes((90, 90, 180)), valid=True,
         commands=[MERL_COMMANDS[0], MERL_COMMANDS[2]], slow=True)
    for what, data in damaged_bytes(good).items():
        case(what, data)
    for what, header in {"dimensions wrap to 0 in int64": (2097152, 2097152, 4194304),
                         "a zero dimension": (4, 0, 8), "a negative dimension": (4, -4, -8),
                         "big-endian header": tuple(struct.unpack("<3i", struct.pack(">3i", *MERL_SMALL))),
                         "dimensions of another size": (2, 4, 8)}.items():
        case(what, merl_bytes(MERL_SMALL, header=header))
    every = np.full((3,) + MERL_SMALL, -1.0)
    case("all cells below the horizon", merl_bytes(MERL_SMALL, every))
    for what, value in {"NaN cell": math.nan, "Inf cell": math.inf}.items():
        p = planes.copy()
        p[1, 0, 0, 0] = value
        case(what, merl_bytes(MERL_SMALL, p))
    # the issue's bomb: a valid 1024 x 1024 x 512 header on a sparse 12 GiB file
    case("sparse 1024 x 1024 x 512 (12 GiB)", struct.pack("<3i", 1024, 1024, 512),
         sparse={"t.binary": 12 + 24 * 1024 * 1024 * 512})
    # the largest table kescl reads (2^23 cells, 201 MB), its first cell NaN
    big = (128, 256, 256)
    for slow, commands in ((False, MERL_COMMANDS[:1]), (True, MERL_COMMANDS)):  # a second per read
        case("largest size, sparse, a NaN first" + (" (every command)" if slow else ""),
             merl_bytes((1, 1, 1), np.full((3, 1, 1, 1), math.nan), header=big), commands=commands, slow=slow,
             sparse={"t.binary": 12 + 24 * math.prod(big)})
    cases.append(Case("MERL .binary", "a MERL named .exr", table_commands("t.exr", "out.binary"),
                      files={"t.exr": good}, subject="t.exr"))
    cases += file_shapes("MERL .binary", "t.binary", MERL_COMMANDS)
    return cases


# --- MoonRay's anisotropic .bsdf (formats/merl-aniso.md) --------------------------------------

ANISO_SMALL = (4, 8, 4, 8)
SIDECAR = ".kescl.json"        # a centre-sampled table's record beside it


def aniso_bytes(dims, values: np.ndarray | None = None, flag: int = 1, header=None) -> bytes:
    """Four little-endian int32 sizes and the reciprocity flag, then float32 RGB triples."""
    if values is None:
        values = np.full(tuple(dims) + (3,), 0.25)
    head = struct.pack("<5i", *(header if header is not None else (*dims, flag)))
    return head + np.ascontiguousarray(values, dtype="<f4").tobytes()


ANISO_COMMANDS = table_commands("t.bsdf", "out.exr")
SIDECAR_JSON = {"format": "kescl-aniso-sampling", "version": 1, "sampling": "centre",
                "spec": "formats/merl-aniso.md"}


@generator("anisotropic .bsdf")
def aniso_cases() -> list[Case]:
    cases = []

    def case(name, data=None, valid=False, commands=None, subject="t.bsdf", **kw):
        files = ({"t.bsdf": data} if data is not None else {}) | kw.pop("files", {})
        cases.append(Case("anisotropic .bsdf", name, commands or ANISO_COMMANDS, files=files,
                          subject=subject, valid=valid, **kw))

    good = aniso_bytes(ANISO_SMALL)
    case("valid 4 x 8 x 4 x 8", good, valid=True)
    case("valid non-reciprocal", aniso_bytes(ANISO_SMALL, flag=0), valid=True, commands=ANISO_COMMANDS[:2])
    case("valid centre-sampled (sidecar)", good, valid=True, commands=ANISO_COMMANDS[:2],
         files={"t.bsdf" + SIDECAR: json.dumps(SIDECAR_JSON).encode()})
    for what, data in damaged_bytes(good).items():
        case(what, data)
    for what, header in {"flag 2": (*ANISO_SMALL, 2), "flag -1": (*ANISO_SMALL, -1),
                         "a zero size": (4, 0, 4, 8, 1), "negative sizes": (-4, -8, 4, 8, 1),
                         "sizes wrap to 0 in int64": (65536, 65536, 65536, 65536, 1),
                         "a MERL header in front": (90, 90, 180, 0, 1)}.items():
        case(what, aniso_bytes(ANISO_SMALL, header=header))
    for what, value in {"NaN cell": math.nan, "Inf cell": math.inf, "negative cell": -0.25}.items():
        v = np.full(ANISO_SMALL + (3,), 0.25)
        v[2, 3, 1, 5, 1] = value
        case(what, aniso_bytes(ANISO_SMALL, v))
    case("every cell 0", aniso_bytes(ANISO_SMALL, np.zeros(ANISO_SMALL + (3,))))
    # one theta_h slab of 1.2 GB (a sparse file), a NaN in its last cell: the value scan must
    # read in bounded pieces
    wide = (1, 3_200_000, 4, 8)
    last = 20 + 12 * math.prod(wide)
    for slow, commands in ((False, ANISO_COMMANDS[:1]), (True, ANISO_COMMANDS)):  # seconds per read
        case("one 1.2 GB slab, sparse, NaN at its end" + (" (every command)" if slow else ""),
             aniso_bytes((1, 1, 1, 1), header=(*wide, 1)), commands=commands, slow=slow,
             sparse={"t.bsdf": last - 12}, tails={"t.bsdf": struct.pack("<3f", math.nan, 0, 0)})
    case("phi_d finer than the tabulator packs", aniso_bytes((1, 1, 1, 1), header=(1, 1, 1, 65536, 1)),
         sparse={"t.bsdf": 20 + 12 * 65536})
    case("more cells than MoonRay counts, sparse", aniso_bytes((1, 1, 1, 1), header=(1, 1, 1, 715_827_883, 0)),
         sparse={"t.bsdf": 20 + 12 * 715_827_883})
    for what, side in {"not JSON": b"{", "another format": json.dumps({**SIDECAR_JSON, "format": "x"}).encode(),
                       "sampling unknown": json.dumps({**SIDECAR_JSON, "sampling": "corner"}).encode(),
                       "a list": b"[1]", "100,000 nested lists": b"[" * 100_000,
                       "latin-1 byte": json.dumps(SIDECAR_JSON).replace("centre", "centr\u00e9").encode()
                       .replace(b"\\u00e9", b"\xe9")}.items():
        case(f"sidecar {what}", good, subject="t.bsdf" + SIDECAR, files={"t.bsdf" + SIDECAR: side})
    case("sidecar is a folder", good, subject="t.bsdf" + SIDECAR, folders=["t.bsdf" + SIDECAR])
    case("sidecar links to /dev/zero", good, subject="t.bsdf" + SIDECAR, links={"t.bsdf" + SIDECAR: "/dev/zero"})
    case("sidecar 1 TiB sparse", good, subject="t.bsdf" + SIDECAR, sparse={"t.bsdf" + SIDECAR: HUGE})
    cases += file_shapes("anisotropic .bsdf", "t.bsdf", ANISO_COMMANDS)
    return cases


# --- EXR tables and environment maps (formats/exr-table.md) ----------------------------------

EXR_ISO, EXR_ANISO = (4, 4, 8), (2, 4, 2, 8)
SIZE_ATTRS = {"theta_h": "kescl:nThetaH", "phi_h": "kescl:nPhiH", "theta_d": "kescl:nThetaD",
              "phi_d": "kescl:nPhiD"}
AXES = {"isotropic": ["theta_h", "theta_d", "phi_d"], "anisotropic": ["theta_h", "phi_h", "theta_d", "phi_d"]}


def exr_bytes(header: dict, channels: dict) -> bytes:
    """An EXR file written by the OpenEXR binding (scanlines, ZIP unless the header says)."""
    import OpenEXR

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage, **header}
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "x.exr")
        OpenEXR.File(header, channels).write(path)
        return Path(path).read_bytes()


def table_header(kind: str, shape) -> dict:
    """The spec's attribute table for a table of this kind and shape."""
    h = {"kescl:format": "kescl-brdf-table", "kescl:version": 1, "kescl:kind": kind, "kescl:axes": AXES[kind],
         **{SIZE_ATTRS[a]: int(n) for a, n in zip(AXES[kind], shape)}, "kescl:reciprocal": 1,
         "kescl:spec": "formats/exr-table.md"}
    if kind == "anisotropic":
        h["kescl:sampling"] = "lower-edge"
    return h


def table_pixels(shape, value=0.25, names="RGB") -> dict:
    """The image of a table: phi_d along x, every other axis down the image."""
    image = np.full((math.prod(shape[:-1]), shape[-1]), value, dtype=np.float32)
    return {c: image.copy() for c in names}


def declare_window(data: bytes, x_max: int, y_max: int) -> bytes:
    """The file with its dataWindow (box2i: x_min, y_min, x_max, y_max) widened in place."""
    at = data.index(b"dataWindow\0box2i\0") + len(b"dataWindow\0box2i\0") + 4
    return data[:at + 8] + struct.pack("<2i", x_max, y_max) + data[at + 16:]


EXR_COMMANDS = table_commands("t.exr", "out.binary", "--non-standard-size", "--isotropize")
ENV_COMMANDS = [["render", "{m.json}", "--env", "{e.exr}", "-o", "{r.png}", "--width", "8", "--spp", "1",
                 "--env-lights", "4"]]


@generator("EXR tables, env maps")
def exr_cases() -> list[Case]:
    cases = []

    def case(name, data, valid=False, commands=EXR_COMMANDS, subject="t.exr", **kw):
        key = "e.exr" if commands is ENV_COMMANDS else "t.exr"
        files = {key: data, "m.json": GGX, **kw.pop("files", {})}
        cases.append(Case("EXR tables, env maps", name, commands, files=files,
                          subject=subject if commands is not ENV_COMMANDS else "e.exr", valid=valid, **kw))

    iso = exr_bytes(table_header("isotropic", EXR_ISO), table_pixels(EXR_ISO))
    aniso = exr_bytes(table_header("anisotropic", EXR_ANISO), table_pixels(EXR_ANISO))
    case("valid isotropic", iso, valid=True, commands=[EXR_COMMANDS[0], EXR_COMMANDS[1], EXR_COMMANDS[3]])
    case("valid anisotropic", aniso, valid=True)
    for kind, shape, good in (("isotropic", EXR_ISO, iso), ("anisotropic", EXR_ANISO, aniso)):
        base = table_header(kind, shape)
        for what, change in {"no kescl:format": {"kescl:format": None}, "format wrong": {"kescl:format": "x"},
                             "version 2": {"kescl:version": 2}, "version as string": {"kescl:version": "1"},
                             "kind unknown": {"kescl:kind": "spectral"}, "kind as number": {"kescl:kind": 3},
                             "no kescl:axes": {"kescl:axes": None},
                             "axes reversed": {"kescl:axes": AXES[kind][::-1]},
                             "axes as string": {"kescl:axes": ",".join(AXES[kind])},
                             "size missing": {"kescl:nThetaH": None},
                             "size as string": {"kescl:nThetaH": str(shape[0])},
                             "size as float": {"kescl:nThetaH": float(shape[0])},
                             "size 0": {"kescl:nThetaH": 0}, "size -4": {"kescl:nThetaH": -4},
                             "sizes past the cell limit": {"kescl:nThetaH": 2**31 - 1},
                             "reciprocal 2": {"kescl:reciprocal": 2}, "reciprocal 0.5": {"kescl:reciprocal": 0.5},
                             "reciprocal as string": {"kescl:reciprocal": "1"},
                             **({"sampling unknown": {"kescl:sampling": "corner"}} if kind == "anisotropic" else {}),
                             "a slice file": {"kescl:format": "kescl-brdf-slices"}}.items():
            header = {k: v for k, v in {**base, **change}.items() if v is not None}
            case(f"{kind} {what}", exr_bytes(header, table_pixels(shape)))
        for what, px in {"channels R, G only": table_pixels(shape, names="RG"),
                         "channels R, G, B, A": table_pixels(shape, names="RGBA"),
                         "channel Y": table_pixels(shape, names="Y"),
                         "image one row short": {c: v[:-1] for c, v in table_pixels(shape).items()},
                         "every cell 0" if kind == "anisotropic" else "every cell the marker":
                             table_pixels(shape, 0.0 if kind == "anisotropic" else -1.0),
                         "negative value": {c: np.where(np.arange(shape[-1]) == 3, -0.5, v).astype(np.float32)
                                            for c, v in table_pixels(shape).items()},
                         "NaN": {c: np.where(np.arange(shape[-1]) == 3, np.nan, v).astype(np.float32)
                                 for c, v in table_pixels(shape).items()}}.items():
            if what == "every cell 0":
                continue                         # an all-black anisotropic table is a table (no marker)
            case(f"{kind} {what}", exr_bytes(base, px))
        for what, data in damaged_bytes(good, sized=False).items():
            case(f"{kind} {what}", data)
        # the offset table follows the header; zeroing the file's last 8-byte words loses scanlines
        case(f"{kind} scanline offsets zeroed", good[:-64] + b"\0" * 64)
    # a kescl header claiming the largest table on a tiny file: the decoder must not allocate it
    big = (1, 16384, 64, 682)
    case("largest declared table, 1 KiB of pixels", exr_bytes({**table_header("anisotropic", big)},
                                                             table_pixels((1, 1, 1, 682))))
    # environment maps: any RGB (or Y) lat-long EXR
    env = exr_bytes({}, {c: np.full((4, 8), 1.0, dtype=np.float32) for c in "RGB"})
    case("valid environment map", env, valid=True, commands=ENV_COMMANDS)
    case("valid environment map (Y)", exr_bytes({}, {"Y": np.full((4, 8), 1.0, dtype=np.float32)}), valid=True,
         commands=ENV_COMMANDS)
    for what, px in {"all black": {c: np.zeros((4, 8), np.float32) for c in "RGB"},
                     "one pixel": {c: np.ones((1, 1), np.float32) for c in "RGB"}}.items():
        case(f"valid environment map, {what}", exr_bytes({}, px), valid=True, commands=ENV_COMMANDS)
    for what, px in {"no R, G, B or Y": {"Z": np.ones((4, 8), np.float32)},
                     "NaN radiance": {c: np.full((4, 8), np.nan, np.float32) for c in "RGB"},
                     "negative radiance": {c: np.full((4, 8), -1.0, np.float32) for c in "RGB"}}.items():
        case(f"environment map {what}", exr_bytes({}, px), commands=ENV_COMMANDS)
    for what, data in damaged_bytes(env, sized=False).items():
        case(f"environment map {what}", data, commands=ENV_COMMANDS)
    case("environment map declaring 65536 x 65536 pixels", declare_window(env, 65535, 65535),
         commands=ENV_COMMANDS)
    case("environment map scanline offsets zeroed", env[:-64] + b"\0" * 64, commands=ENV_COMMANDS)
    cases += [Case("EXR tables, env maps", f"environment map {c.name}", ENV_COMMANDS, files={"m.json": GGX},
                   subject="e.exr", folders=c.folders, links=c.links, sparse=c.sparse)
              for c in file_shapes("EXR tables, env maps", "e.exr", ENV_COMMANDS)]
    cases += file_shapes("EXR tables, env maps", "t.exr", EXR_COMMANDS)
    return cases


# --- RGL tensor files (formats/rgl.md) --------------------------------------------------------

TENSOR_MAGIC = b"tensor_file\0"
TENSOR_TYPES = {np.dtype(np.uint8): 1, np.dtype(np.float32): 10, np.dtype(np.float64): 11}


def tensor_bytes(fields: dict, version=(1, 0), declared: dict | None = None) -> bytes:
    """Mitsuba's tensor file: magic, version, field count, the field table, then each field's
    C-order data at an 8-byte-aligned offset. ``declared`` overrides a field's table entry
    (name -> (ndim, type code, offset, shape)) without changing the data written."""
    arrays = {k: np.ascontiguousarray(v) for k, v in fields.items()}
    table_size = sum(2 + len(k.encode()) + 2 + 1 + 8 + 8 * a.ndim for k, a in arrays.items())
    offset = len(TENSOR_MAGIC) + 2 + 4 + table_size
    entries, blobs = [], []
    for name, a in arrays.items():
        offset += -offset % 8
        ndim, code, at, shape = (declared or {}).get(name, (a.ndim, TENSOR_TYPES[a.dtype], offset, a.shape))
        raw = name.encode("latin-1") if isinstance(name, str) else name
        entries.append(struct.pack("<H", len(raw)) + raw + struct.pack("<HBQ", ndim, code, at)
                       + struct.pack(f"<{len(shape)}Q", *shape))
        blobs.append((offset, a.astype(a.dtype.newbyteorder("<")).tobytes()))
        offset += a.nbytes
    out = bytearray(TENSOR_MAGIC + bytes(version) + struct.pack("<I", len(arrays)) + b"".join(entries))
    for at, blob in blobs:
        out += b"\0" * (at - len(out)) + blob
    return bytes(out)


def rgl_fields(n_theta=3, n_phi=1, res=8) -> dict:
    """An RGB file of the spec's fields: a flat density everywhere, one colour."""
    f32 = np.float32
    return {"description": np.frombuffer(b"corpus", np.uint8),
            "theta_i": np.linspace(0.0, 1.2, n_theta, dtype=f32),
            "phi_i": np.linspace(-np.pi, np.pi, n_phi, dtype=f32) if n_phi > 1 else np.zeros(1, f32),
            "ndf": np.full((res, res), 1.0 / np.pi, f32), "sigma": np.full((res, res), 0.5, f32),
            "vndf": np.ones((n_phi, n_theta, res, res), f32),
            "luminance": np.ones((n_phi, n_theta, res, res), f32),
            "rgb": np.full((n_phi, n_theta, 3, res, res), 0.1, f32), "jacobian": np.ones(1, np.uint8)}


RGL_COMMANDS = table_commands("t.rgl.bsdf", "out.exr")


@generator("RGL tensor .bsdf")
def rgl_cases() -> list[Case]:
    cases = []

    def case(name, data, valid=False, commands=RGL_COMMANDS, **kw):
        cases.append(Case("RGL tensor .bsdf", name, commands, files={"t.rgl.bsdf": data}, subject="t.rgl.bsdf",
                          valid=valid, **kw))

    good_fields = rgl_fields()
    good = tensor_bytes(good_fields)
    readers = [RGL_COMMANDS[0], RGL_COMMANDS[3]]       # convert and render refuse an RGL file by design
    case("valid isotropic", good, valid=True, commands=readers)
    case("valid anisotropic", tensor_bytes(rgl_fields(n_phi=5)), valid=True, commands=readers)
    cases.append(Case("RGL tensor .bsdf", "valid, named .bsdf", [["info", "{t.bsdf}"],
                      ["import-brdf", "{t.bsdf}", "-o", "{out.capture}"]], files={"t.bsdf": good}, valid=True))
    for what, data in damaged_bytes(good).items():
        if what != "one byte too many":             # data after the last field is allowed
            case(what, data)
    case("magic only", TENSOR_MAGIC)
    case("version 2.0", tensor_bytes(good_fields, version=(2, 0)))
    case("0 fields", TENSOR_MAGIC + bytes((1, 0)) + struct.pack("<I", 0))
    case("4 billion fields", TENSOR_MAGIC + bytes((1, 0)) + struct.pack("<I", 2**32 - 1) + b"\0" * 64)
    case("field table cut", good[:40])
    rgb = good_fields["rgb"]
    for what, entry in {"9 dimensions": (9, 10, 0, (1,) * 9), "type code 12": (5, 12, 0, rgb.shape),
                        "offset past the end": (5, 10, 2**40, rgb.shape),
                        "offset wraps with the size": (5, 10, 2**64 - 8, rgb.shape),
                        "shape of 2^40 elements": (5, 10, 64, (1, 1, 3, 2**20, 2**20)),
                        "shape whose product wraps in int64": (5, 10, 64, (2**32, 2**32, 1, 1, 1))}.items():
        case(f"rgb {what}", tensor_bytes(good_fields, declared={"rgb": entry}))
    for name in ("theta_i", "ndf", "vndf", "rgb", "jacobian", "description", "sigma", "luminance"):
        case(f"without {name}", tensor_bytes({k: v for k, v in good_fields.items() if k != name}))
    case("name not UTF-8", tensor_bytes({**{k: v for k, v in good_fields.items() if k != "rgb"},
                                         "rgb\xe9": good_fields["rgb"]}))
    case("spectral", tensor_bytes({**{k: v for k, v in good_fields.items() if k != "rgb"},
                                   "wavelengths": np.linspace(400, 700, 4, dtype=np.float32),
                                   "spectra": np.ones((1, 3, 4, 8, 8), np.float32)}))
    for what, change in {"rgb with 4 dimensions": {"rgb": rgb[0]},
                         "rgb for another node count": {"rgb": np.concatenate([rgb, rgb], axis=1)},
                         "rgb with 2 channels": {"rgb": rgb[:, :, :2]},
                         "vndf 1 x 1": {"vndf": np.ones((1, 3, 1, 1), np.float32)},
                         "ndf NaN": {"ndf": np.full((8, 8), np.nan, np.float32)},
                         "rgb Inf": {"rgb": np.full(rgb.shape, np.inf, np.float32)},
                         "rgb negative": {"rgb": -rgb},
                         "vndf all 0": {"vndf": np.zeros((1, 3, 8, 8), np.float32)},
                         "sigma 0": {"sigma": np.zeros((8, 8), np.float32)},
                         "theta_i decreasing": {"theta_i": good_fields["theta_i"][::-1].copy()},
                         "theta_i repeated": {"theta_i": np.zeros(3, np.float32)},
                         "theta_i as float64": {"theta_i": good_fields["theta_i"].astype(np.float64)},
                         "jacobian empty": {"jacobian": np.zeros(0, np.uint8)},
                         "description not UTF-8": {"description": np.frombuffer(b"\xff\xfe", np.uint8)}}.items():
        ok = what in ("theta_i as float64", "description not UTF-8")  # the spec's types are what kescl writes
        case(what, tensor_bytes({**good_fields, **change}), valid=ok, commands=readers if ok else RGL_COMMANDS)
    narrow = rgl_fields(n_phi=3)
    narrow["phi_i"] = np.array([0.0, 1e-6, 2e-6], np.float32)
    case("phi_i nodes a millionth of a turn apart", tensor_bytes(narrow))
    # a field of 2^28 float64 (2 GiB) in a sparse file: within the per-field limit, not the total
    big = {**good_fields}
    entry = (5, 11, 0, (1, 3, 3, 4096, 7281))
    head = tensor_bytes(big, declared={"rgb": entry})
    at = len(head) + 8 - len(head) % 8
    case("rgb of 268 million float64, sparse", tensor_bytes(big, declared={"rgb": (*entry[:2], at, entry[3])}),
         sparse={"t.rgl.bsdf": at + 8 * math.prod(entry[3])})
    cases += file_shapes("RGL tensor .bsdf", "t.rgl.bsdf", RGL_COMMANDS)
    return cases


# --- USD scenes for `kescl bake` (formats/usd-material.md, "kescl bake") ----------------------

SCENE = """#usda 1.0
(
    defaultPrim = "World"
{layer}
)

def Xform "World"
{{
    def Scope "Looks"
    {{
        def Material "Fabric"
        {{
            token outputs:kescl:surface.connect = </World/Looks/Fabric/KesclFabric.outputs:surface>

            def Shader "KesclFabric"
            {{
                uniform token info:id = "kescl_fabric"
{inputs}
                token outputs:surface
            }}
        }}
    }}

    def Mesh "Drape" (
        prepend apiSchemas = ["MaterialBindingAPI"]
    )
    {{
        int[] faceVertexCounts = [3]
        int[] faceVertexIndices = [0, 1, 2]
        rel material:binding = </World/Looks/Fabric>
        point3f[] points = [(0, 0, 0), (1, 0, 0), (1, 1, 0)]
    }}
}}
"""
# small tables, so a control bakes in seconds (the spec's defaults are merl,exr at full size)
SCENE_INPUTS = {"modelFile": 'asset inputs:modelFile = @./m.json@',
                "bakeTables": 'string inputs:bakeTables = "aniso"',
                "bakeAnisoShape": 'string inputs:bakeAnisoShape = "4,8,4,8"'}
MODEL = json.dumps({"format": "kescl-model", "version": 1, "model": "ggx-aniso",
                    "params": {"alpha_x": 0.2, "alpha_y": 0.4}}).encode()
BAKE = [["bake", "{scene.usda}"]]
READ_SCENE = BAKE + [["info", "{scene.usda}"]]   # info describes a scene; bake checks its materials
MATERIAL = "/World/Looks/Fabric"   # a failed material is named in the last line


def scene_text(layer: str = "", **inputs) -> bytes:
    lines = {**SCENE_INPUTS, **inputs}
    return SCENE.format(layer=layer, inputs="\n".join(" " * 16 + v for v in lines.values() if v)).encode()


@generator("USD scenes (bake)")
def usd_cases() -> list[Case]:
    cases = []

    def case(name, scene=None, valid=False, subject="scene.usda", commands=BAKE, files=None, **kw):
        base = {"m.json": MODEL} if files is None else files
        cases.append(Case("USD scenes (bake)", name, commands,
                          files={**base, **({"scene.usda": scene} if scene is not None else {})},
                          subject=subject, valid=valid, **kw))

    case("valid one-material scene", scene_text(), valid=True, commands=READ_SCENE)
    for what, data in {"empty file": b"", "garbage after the magic": b"#usda 1.0\n(\n  garbage",
                       "binary garbage": bytes(range(256)) * 4, "crate magic, truncated": b"PXR-USDC" + b"\0" * 8,
                       "UTF-16": scene_text().decode().encode("utf-16"),
                       "truncated in half": scene_text()[: len(scene_text()) // 2]}.items():
        case(what, data, commands=READ_SCENE)
    for what, line in {
        "modelFile as string": 'string inputs:modelFile = "./m.json"',
        "modelFile as int": "int inputs:modelFile = 3",
        "modelFile as asset array": "asset[] inputs:modelFile = [@./m.json@]",
        "modelFile missing": "",
        "modelFile empty": "asset inputs:modelFile = @@",
        "modelFile @/dev/zero@": "asset inputs:modelFile = @/dev/zero@",
        "modelFile @../../etc/passwd@": "asset inputs:modelFile = @../../etc/passwd@",
        "modelFile absolute /etc/passwd": "asset inputs:modelFile = @/etc/passwd@",
        "modelFile absolute path outside the tree": "asset inputs:modelFile = @/tmp/m.json@",
        "modelFile not there": "asset inputs:modelFile = @./nothing.json@",
        "modelFile a folder": "asset inputs:modelFile = @./models@",
    }.items():
        case(what, scene_text(modelFile=line), subject=MATERIAL, folders=["models"] if "folder" in what else [])
    case("modelFile links to /dev/zero", scene_text(modelFile="asset inputs:modelFile = @./zero.json@"),
         subject=MATERIAL, links={"zero.json": "/dev/zero"})
    case("modelFile 1 TiB sparse", scene_text(), subject=MATERIAL, files={}, sparse={"m.json": HUGE})
    case("modelFile not a model", scene_text(), subject=MATERIAL, files={"m.json": b"[" * 100_000})
    for what, shape in {"shape bomb 90,1000000,90,180": "90,1000000,90,180", "shape 2^64": f"{2**64},1,1,1",
                        "shape of 3 numbers": "4,8,8", "shape with a 0": "4,8,0,8", "shape negative": "4,-8,4,8",
                        "shape words": "four,8,4,8", "shape 1e3": "1e3,8,4,8",
                        "shape 200,000 digits": "9" * 200_000 + ",8,4,8"}.items():
        case(what, scene_text(bakeAnisoShape=f'string inputs:bakeAnisoShape = "{shape}"'), subject=MATERIAL)
    case("shape as int array", scene_text(bakeAnisoShape="int[] inputs:bakeAnisoShape = [4, 8, 4, 8]"),
         subject=MATERIAL)
    case("tables unknown", scene_text(bakeTables='string inputs:bakeTables = "merl,bogus"'), subject=MATERIAL)
    case("tables as int", scene_text(bakeTables="int inputs:bakeTables = 1"), subject=MATERIAL)
    case("scene.kescl exists as a file", scene_text(), subject="scene.kescl",
         files={"m.json": MODEL, "scene.kescl": b"not a folder"})
    case("scene.baked.usda exists as a folder", scene_text(), subject="scene.baked.usda",
         folders=["scene.baked.usda"])
    # USD skips a sublayer it cannot read (a device holds no layer) with a warning, as a renderer
    # does, and reads nothing from it: the bake completes
    case("sublayer linking to /dev/zero", scene_text(layer='    subLayers = [@./zero.usda@]'),
         links={"zero.usda": "/dev/zero"}, valid=True)
    case("sublayer @/dev/zero@", scene_text(layer='    subLayers = [@/dev/zero@]'), valid=True, slow=True)
    case("sublayer of itself", scene_text(layer='    subLayers = [@./scene.usda@]'), valid=True, slow=True)
    for c in file_shapes("USD scenes (bake)", "scene.usda", READ_SCENE):
        case(f"scene {c.name}", files={"m.json": MODEL}, subject="scene.usda", folders=c.folders, links=c.links,
             sparse=c.sparse, commands=c.commands)
    return cases
