"""Capture files (formats/capture.md): read, write, validate, describe, CSV import/export.

A capture file is text: a ``# kescl-capture 1`` line, a JSON header on
``#``-prefixed lines, one line of column names, then one whitespace-separated
row per sample. Numbers are written with repr(), which round-trips float64
exactly, so the header's ``samples_sha256`` can be checked on every read.
"""

from __future__ import annotations

import csv
import datetime as _dt
import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kescl.errors import KesclError
from kescl.fileio import atomic_write, sha256_file
from kescl.geometry import angles_to_dirs
from kescl.schema import NUMBER, STRING, numbers, validate

FORMAT_NAME = "kescl-capture"
FORMAT_VERSION = 1
MAGIC = f"# {FORMAT_NAME} {FORMAT_VERSION}"

GEOMETRY = ("theta_i", "phi_i", "theta_o", "phi_o")
VALUE = ("f_r", "f_g", "f_b")
RAW = ("raw_r", "raw_g", "raw_b")
SPREAD = ("spread_r", "spread_g", "spread_b")
EXPOSURE = ("exposure_ms",)
WHITE = ("white_r", "white_g", "white_b")
COLUMNS_CALIBRATED = GEOMETRY + VALUE                       # CSV imports
COLUMNS_MEASURED = GEOMETRY + VALUE + RAW + SPREAD + EXPOSURE + WHITE  # device captures

UNITS = {
    "theta_i, phi_i, theta_o, phi_o": "degrees, fabric frame (x = weft, y = warp, z = normal)",
    "f_r, f_g, f_b": "calibrated BRDF, 1/sr",
    "raw_r, raw_g, raw_b": "camera ROI mean, DN (dark-subtracted)",
    "spread_r, spread_g, spread_b": "camera ROI standard deviation, DN",
    "exposure_ms": "milliseconds",
    "white_r, white_g, white_b": "white-reference signal rate, DN/ms",
}

# A full-plan capture (33,424 samples) is about 12 MB; a file far larger is not a capture.
MAX_CAPTURE_BYTES = 128 * 2**20

# The header keys readers use, with their types (formats/capture.md, "Header keys"); others are ignored.
_OBJECT_OR_NULL = {"type": ["object", "null"]}
HEADER_SCHEMA = {
    "type": "object",
    "properties": {
        "format": {"const": FORMAT_NAME}, "version": {"const": FORMAT_VERSION, "type": "integer"},
        "n_samples": {"type": "integer", "minimum": 1},
        "columns": {"type": "array", "items": STRING},
        "samples_sha256": STRING,
        "channels": {"enum": [1, 3], "type": "integer"},
        "device": {"type": "object", "properties": {k: STRING for k in ("maker", "model", "serial",
                                                                          "firmware")}},
        "port": {"type": ["string", "null"]},
        "sim": _OBJECT_OR_NULL,
        "plan": {"type": "object", "properties": {"name": STRING, "sha256": STRING,
                                                  "n_poses": {"type": "integer", "minimum": 1}}},
        "white_reference": {"type": "object", "properties": {
            "plate": STRING, "reflectance": NUMBER,
            "readings": {"type": "array", "items": {"type": "object", "properties": {
                "theta_i": NUMBER, "rate": numbers(3), "raw": numbers(3), "spread": numbers(3),
                "exposure_ms": NUMBER, "time": NUMBER}}}}},
        "roi_pixels": {"type": ["integer", "null"], "minimum": 1},
        "started": STRING, "finished": STRING, "created": STRING,
        "duration_s": NUMBER, "sessions": {"type": "integer", "minimum": 1},
        "driver": _OBJECT_OR_NULL, "link": _OBJECT_OR_NULL,
        "source": {"type": "object", "properties": {"kind": STRING, "file": STRING, "sha256": STRING}},
        "ignored_columns": {"type": "array", "items": STRING},
    },
}

THETA_RANGE = (0.0, 90.0)
PHI_RANGE = (-360.0, 360.0)


def utc_now() -> str:
    """ISO-8601 UTC timestamp with seconds, as every header stores them."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


@dataclass
class Capture:
    """One capture: header metadata and per-sample arrays (geometry in DEGREES, values in 1/sr)."""

    meta: dict
    theta_i: np.ndarray
    phi_i: np.ndarray
    theta_o: np.ndarray
    phi_o: np.ndarray
    value: np.ndarray                      # (N, 3) calibrated BRDF, 1/sr
    raw: np.ndarray | None = None          # (N, 3) ROI mean, DN
    exposure: np.ndarray | None = None     # (N,) ms
    spread: np.ndarray | None = None       # (N, 3) ROI standard deviation, DN
    white: np.ndarray | None = None        # (N, 3) white-reference signal rate used, DN/ms

    @property
    def n(self) -> int:
        return int(self.theta_i.shape[0])

    def directions(self) -> tuple[np.ndarray, np.ndarray]:
        """(wi, wo) unit vectors (N, 3) in the fabric frame."""
        return angles_to_dirs(*(np.radians(a) for a in
                                (self.theta_i, self.phi_i, self.theta_o, self.phi_o)))

    def content_hash(self) -> str:
        """SHA-256 of the samples: float64 little-endian rows (theta_i, phi_i, theta_o, phi_o, r, g, b)."""
        rows = np.column_stack([self.theta_i, self.phi_i, self.theta_o, self.phi_o, self.value])
        return hashlib.sha256(np.ascontiguousarray(rows, dtype="<f8").tobytes()).hexdigest()

    def _table(self) -> tuple[tuple[str, ...], np.ndarray]:
        geometry = np.column_stack([self.theta_i, self.phi_i, self.theta_o, self.phi_o, self.value])
        if self.raw is None:
            return COLUMNS_CALIBRATED, geometry
        extra = np.column_stack([self.raw, self.spread, self.exposure, self.white])
        return COLUMNS_MEASURED, np.column_stack([geometry, extra])


# --- validation (one place for files and CSV imports) ----------------------------------

def _limits(name: str) -> tuple[float, float]:
    if name.startswith("theta"):
        return THETA_RANGE
    if name.startswith("phi"):
        return PHI_RANGE
    return (0.0, math.inf)


def _check_table(where: str, columns, table: np.ndarray, label) -> None:
    """Refuse non-finite numbers, out-of-range angles and negative readings.

    ``label(k)`` names row k in the message ("line 12" in a file, "sample 3" when writing).
    """
    lo = np.array([_limits(c)[0] for c in columns])
    hi = np.array([_limits(c)[1] for c in columns])
    is_exposure = np.array([c == "exposure_ms" for c in columns])
    finite = np.isfinite(table)
    bad = ~finite | (table < lo) | (table > hi) | (is_exposure & (table <= 0))
    if not bad.any():
        return
    k, j = divmod(int(np.argmax(bad)), len(columns))   # first bad cell in reading order
    name, v = columns[j], table[k, j]
    at = f"{where} {label(k)}: {name}"
    if not finite[k, j]:
        raise KesclError(f"{at} is {'NaN' if math.isnan(v) else 'not finite'}; every value must be "
                         f"a finite number.")
    if name.startswith(("theta", "phi")):
        raise KesclError(f"{at} = {v:g} degrees is outside [{lo[j]:g}, {hi[j]:g}] degrees.")
    if name == "exposure_ms":
        raise KesclError(f"{at} = {v:g} is not a positive exposure time.")
    raise KesclError(f"{at} = {v:g} is negative; BRDF values and readings must be zero or more.")


# --- capture files ----------------------------------------------------------------------

def write_capture(path, capture: Capture) -> None:
    """Write ``capture`` to ``path`` atomically (temp + fsync + rename), header and rows."""
    columns, table = capture._table()
    meta = {k: v for k, v in capture.meta.items()
            if k not in ("format", "version", "n_samples", "columns", "samples_sha256", "units")}
    header = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        **meta,
        "n_samples": capture.n,
        "columns": list(columns),
        "units": {k: v for k, v in UNITS.items() if k.split(",")[0] in columns},
        "samples_sha256": capture.content_hash(),
    }
    _check_table(str(path), columns, table, lambda k: f"sample {k + 1}")
    with atomic_write(path, "w") as fh:
        fh.write(MAGIC + "\n")
        # One top-level key per line: readable, greppable, still one JSON object.
        items = [f"#  {json.dumps(k)}: {json.dumps(v)}" for k, v in header.items()]
        fh.write("# {\n" + ",\n".join(items) + "\n# }\n")
        fh.write(" ".join(columns) + "\n")
        fh.writelines(" ".join(map(repr, row)) + "\n" for row in table.tolist())


def read_capture(path) -> Capture:
    """Read and validate a capture file; KesclError naming the file and line on any problem."""
    from kescl.fileio import read_bounded

    path = Path(path)
    try:
        text = read_bounded(path, MAX_CAPTURE_BYTES, "a capture file").decode("ascii")
    except UnicodeDecodeError:
        raise KesclError(f"{path} is not a kescl capture file (it is not ASCII text).") from None
    lines = text.split("\n")
    if not lines[0].startswith(f"# {FORMAT_NAME} "):
        raise KesclError(f"{path} is not a kescl capture file (line 1 is not '{MAGIC}'); "
                         f"import CSV measurements with `kescl import-csv`.")
    version = lines[0][len(f"# {FORMAT_NAME} "):].strip()
    if version != str(FORMAT_VERSION):
        raise KesclError(f"{path} line 1: capture format version '{version}' is not supported "
                         f"(this kescl reads version {FORMAT_VERSION}).")
    k = 1
    while k < len(lines) and lines[k].startswith("#"):
        k += 1
    try:
        header = json.loads("\n".join(line[1:] for line in lines[1:k]))
    except json.JSONDecodeError as exc:
        raise KesclError(f"{path} line {exc.lineno + 1}: the header is not valid JSON ({exc.msg}).") from None
    except RecursionError:
        raise KesclError(f"{path}: the header nests too deeply to be a capture header.") from None
    if not isinstance(header, dict) or not isinstance(header.get("columns"), list) \
            or not isinstance(header.get("n_samples"), int):
        raise KesclError(f"{path}: the header lacks 'columns' or 'n_samples'; the file is damaged.")
    validate(header, HEADER_SCHEMA, f"{path} header", end="; the file is damaged")
    columns = tuple(header["columns"])
    if columns not in (COLUMNS_CALIBRATED, COLUMNS_MEASURED):
        raise KesclError(f"{path}: header columns {list(columns)} are not a capture layout "
                         f"this kescl knows.")
    if k >= len(lines) or tuple(lines[k].split()) != columns:
        raise KesclError(f"{path} line {k + 1}: expected the column line '{' '.join(columns)}'.")
    first_row = k + 2                            # 1-based line number of the first sample
    body = lines[k + 1:]
    torn = body and body[-1] != ""               # no newline after the last row
    rows = body[:-1] if not torn else body
    n_expected = header["n_samples"]
    if torn or len(rows) < n_expected:
        got = len(rows) - (1 if torn else 0)
        raise KesclError(f"{path} is truncated: it holds {max(got, 0)} complete sample(s) of the "
                         f"{n_expected} its header promises (the file ends at line {first_row + len(rows) - 1}).")
    if len(rows) > n_expected:
        raise KesclError(f"{path} line {first_row + n_expected}: more rows than the header's "
                         f"n_samples = {n_expected}; the file is damaged.")
    table = _parse_rows(str(path), rows, len(columns), first_row)
    _check_table(str(path), columns, table, lambda k: f"line {first_row + k}")
    cap = _from_table(header, columns, table)
    want = header.get("samples_sha256")
    if want is not None and cap.content_hash() != want:
        raise KesclError(f"{path}: the samples do not match the header's samples_sha256, so the file was "
                         f"edited or corrupted; re-create it (import-csv or capture).")
    return cap


def _parse_rows(where: str, rows: list[str], ncols: int, first_line: int) -> np.ndarray:
    """Whitespace-separated numbers to an (N, ncols) array; the slow path finds the bad line."""
    from kescl.text import parse_number

    try:
        if not any("_" in r for r in rows):              # float() would read 1_000 as 1000
            table = np.array([r.split() for r in rows], dtype=np.float64)
            if table.shape == (len(rows), ncols):
                return table
    except ValueError:
        pass
    for i, r in enumerate(rows):
        cells = r.split()
        if len(cells) != ncols:
            raise KesclError(f"{where} line {first_line + i}: {len(cells)} numbers where the column "
                             f"line has {ncols}.")
        for c in cells:
            try:
                parse_number(c)
            except ValueError:
                raise KesclError(f"{where} line {first_line + i}: '{c}' is not a number.") from None
    return np.zeros((0, ncols))  # unreachable: the fast path failed for a reason found above


def _from_table(meta: dict, columns, table: np.ndarray) -> Capture:
    col = {name: table[:, j] for j, name in enumerate(columns)}
    measured = columns == COLUMNS_MEASURED

    def stack(names):
        return np.column_stack([col[n] for n in names])

    return Capture(meta=meta, theta_i=col["theta_i"].copy(), phi_i=col["phi_i"].copy(),
                   theta_o=col["theta_o"].copy(), phi_o=col["phi_o"].copy(), value=stack(VALUE),
                   raw=stack(RAW) if measured else None,
                   spread=stack(SPREAD) if measured else None,
                   exposure=col["exposure_ms"].copy() if measured else None,
                   white=stack(WHITE) if measured else None)


# --- plain CSV ------------------------------------------------------------------------

CSV_RGB = ("r", "g", "b")


def import_csv(csv_path, out_path) -> Capture:
    """Convert a plain CSV of calibrated BRDF samples into a capture file; refuse bad rows by line."""
    from kescl.text import csv_header, csv_records, parse_number, read_text

    csv_path = Path(csv_path)
    where = str(csv_path)
    records = csv_records(read_text(csv_path, "a CSV of samples"), where)
    header_line, names = csv_header(records, where,
                                    "theta_i, phi_i, theta_o, phi_o and value or r, g, b")
    names = [c.strip().lower() for c in names]
    has_rgb = all(c in names for c in CSV_RGB)
    has_value = "value" in names
    if has_rgb and has_value:
        raise KesclError(f"{where} line {header_line}: has both a value column and r, g, b columns; "
                         f"keep one.")
    values = CSV_RGB if has_rgb else ("value",)
    missing = [c for c in GEOMETRY if c not in names]
    if not (has_rgb or has_value):
        missing += ["value (or r, g, b)"]
    if missing:
        raise KesclError(f"{where} line {header_line}: missing column(s) {', '.join(missing)}.")
    wanted = GEOMETRY + values
    index = [names.index(c) for c in wanted]
    numbers, lines = [], []                     # parsed row by row: the cells are never all held
    for line, cells in records:
        if len(cells) != len(names):
            raise KesclError(f"{where} line {line}: {len(cells)} cells where the header has {len(names)}.")
        for j, c in enumerate(index):
            cell = cells[c].strip()
            try:
                numbers.append(parse_number(cell))
            except ValueError:
                raise KesclError(f"{where} line {line}: {wanted[j]} '{cell}' is not a number.") from None
        lines.append(line)
    if not lines:
        raise KesclError(f"{where} has a header but no samples.")
    table = np.array(numbers, dtype=np.float64).reshape(len(lines), len(wanted))
    _check_table(where, wanted, table, lambda k: f"line {lines[k]}")
    value = table[:, 4:] if has_rgb else np.repeat(table[:, 4:5], 3, axis=1)
    meta = {
        "source": {"kind": "csv", "file": csv_path.name, "sha256": sha256_file(csv_path)},
        "channels": 3 if has_rgb else 1,
        "created": utc_now(),
        "ignored_columns": [c for c in names if c not in wanted],
    }
    cap = Capture(meta=meta, theta_i=table[:, 0], phi_i=table[:, 1], theta_o=table[:, 2],
                  phi_o=table[:, 3], value=value)
    write_capture(out_path, cap)
    return cap


def export_csv(capture_path, csv_path) -> Capture:
    """Write a capture's geometry and calibrated values as a plain CSV (value, or r, g, b)."""
    cap = read_capture(capture_path)
    mono = cap.meta.get("channels") == 1
    with atomic_write(csv_path, "w") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(GEOMETRY + (("value",) if mono else CSV_RGB))
        values = cap.value[:, :1] if mono else cap.value
        geometry = np.column_stack([cap.theta_i, cap.phi_i, cap.theta_o, cap.phi_o])
        w.writerows([*map(repr, g), *map(repr, v)] for g, v in zip(geometry.tolist(), values.tolist()))
    return cap


# --- kescl info ---------------------------------------------------------------------------

def describe_capture(path) -> str:
    """A multi-line human-readable summary of a capture file (what `kescl info` prints)."""
    cap = read_capture(path)
    m = cap.meta
    out = [f"{path}: kescl capture (format version {m.get('version')}), {cap.n} samples"]
    src = m.get("source", {})
    if src.get("kind") == "csv":
        out.append(f"  source:      CSV import of {src.get('file')} (sha256 {src.get('sha256', '')[:16]}…)")
    dev = m.get("device")
    if dev:
        out.append(f"  device:      {dev.get('maker')} {dev.get('model')} serial {dev.get('serial')} "
                   f"firmware {dev.get('firmware')} on {m.get('port')}")
    if m.get("sim"):
        s = m["sim"]
        out.append("  virtual:     " + ", ".join(f"{k}={v}" for k, v in s.items()))
    plan = m.get("plan")
    if plan:
        out.append(f"  plan:        {plan.get('name')} ({plan.get('n_poses')} poses, "
                   f"sha256 {plan.get('sha256', '')[:16]}…)")
    white = m.get("white_reference")
    if white:
        out.append(f"  white:       plate {white.get('plate')}, reflectance {white.get('reflectance')}")
    if m.get("started"):
        out.append(f"  time:        {m.get('started')} → {m.get('finished')} "
                   f"({m.get('duration_s', 0):.1f} s capturing)")
    elif m.get("created"):
        out.append(f"  created:     {m['created']}")
    out.append(f"  channels:    {m.get('channels', 3)} ({'achromatic' if m.get('channels') == 1 else 'RGB'})")
    for name, arr in (("theta_i", cap.theta_i), ("phi_i", cap.phi_i),
                      ("theta_o", cap.theta_o), ("phi_o", cap.phi_o)):
        out.append(f"  {name + ':':<12} {arr.min():g} … {arr.max():g} degrees "
                   f"({len(np.unique(arr))} distinct)")
    v = cap.value
    out.append(f"  BRDF (1/sr): min {v.min():.4g}, median {np.median(v):.4g}, max {v.max():.4g}")
    if cap.exposure is not None:
        out.append(f"  exposure:    {cap.exposure.min():.4g} … {cap.exposure.max():.4g} ms")
    link = m.get("link")
    if link:
        out.append("  link:        " + ", ".join(f"{k} {v}" for k, v in link.items()))
    out.append(f"  samples sha256: {cap.content_hash()}")
    return "\n".join(out)
