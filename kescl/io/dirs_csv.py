"""Direction CSVs for `kescl eval`: columns theta_i, phi_i, theta_o, phi_o in degrees, read by the
same record rule as import-csv's samples (kescl.text.csv_records)."""

from __future__ import annotations

import csv
import math
import sys

import numpy as np

from kescl.errors import KesclError
from kescl.fileio import atomic_write

ANGLE_COLUMNS = ("theta_i", "phi_i", "theta_o", "phi_o")
# Zenith angles must lie in [0, 90] degrees; azimuths are free but finite.
ZENITH = {"theta_i", "theta_o"}


def read_direction_csv(path: str):
    """(header, rows, angles (N, 4) in degrees); errors name the file and line."""
    from kescl.text import csv_header, csv_records, parse_number, read_text

    name = "stdin" if path == "-" else path
    reader = csv_records(read_text(path, "a CSV of directions"), name)
    header_line, header = csv_header(reader, name, ", ".join(ANGLE_COLUMNS))
    header = [h.strip() for h in header]
    names = [h.lower() for h in header]      # column names are case-insensitive, as import-csv's
    missing = [c for c in ANGLE_COLUMNS if c not in names]
    if missing:
        raise KesclError(f"{name}: line {header_line}: missing column(s) {', '.join(missing)} "
                         f"(need {', '.join(ANGLE_COLUMNS)}, in degrees).")
    cols = [names.index(c) for c in ANGLE_COLUMNS]
    rows, angles = [], []
    for lineno, row in reader:
        if len(row) != len(header):
            raise KesclError(f"{name}: line {lineno}: {len(row)} fields, the header has {len(header)}.")
        vals = []
        for c, col in zip(cols, ANGLE_COLUMNS):
            try:
                v = parse_number(row[c])
            except ValueError:
                raise KesclError(f"{name}: line {lineno}: {col} = {row[c]!r} is not a number.") from None
            if not math.isfinite(v):
                raise KesclError(f"{name}: line {lineno}: {col} is {row[c]!r}; angles must be finite.")
            if col in ZENITH and not 0.0 <= v <= 90.0:
                raise KesclError(f"{name}: line {lineno}: {col} = {v:g} deg is outside [0, 90].")
            vals.append(v)
        rows.append(row)
        angles.append(vals)
    return header, rows, np.asarray(angles, dtype=np.float64).reshape(-1, 4)


def write_rows(path: str | None, header, rows, values: np.ndarray) -> None:
    """The input rows with value columns appended, to a file (atomically) or stdout."""
    def emit(fh):
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(header)
        for row, v in zip(rows, values):
            w.writerow(list(row) + [repr(float(x)) for x in v])

    if path is None or path == "-":
        emit(sys.stdout)
    else:
        with atomic_write(path, "w") as fh:
            emit(fh)
