"""Text inputs (plans, CSVs, capture rows): bounded, UTF-8, strict numbers, CSV rows by line.

Every decode problem becomes one sentence naming the file and the line:
a byte that is not UTF-8 (latin-1, UTF-16), a CSV field larger than the
CSV reader allows, a delimiter other than the comma, and numbers written
in ways Python accepts but a measurement file should not hold (``1_000``).
"""

from __future__ import annotations

import csv
import io
import re
import sys

from kescl.errors import KesclError
from kescl.fileio import read_bounded

# Plans, CSVs of samples or directions: a full-hemisphere plan is about 1 MB, a CSV of 500,000
# samples about 30 MB. Larger files are refused before they are read, which keeps a reader's peak
# memory well under 1 GB whatever the file holds.
MAX_TEXT_BYTES = 32 * 2**20
MAX_CELL_CHARS = 1000          # the longest cell a number or a column name needs, with room to spare

_NUMBER = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|[+-]?(?:nan|inf|infinity)",
                     re.IGNORECASE | re.ASCII)


def parse_number(text: str) -> float:
    """A decimal number as a measurement file writes one; ValueError for anything else.

    Stricter than float(): no digit separators (``1_000``), no embedded
    whitespace, no non-ASCII digits. 'nan' and 'inf' are read (and refused
    by the callers' range checks with their own words).
    """
    cell = text.strip()
    if not _NUMBER.fullmatch(cell):
        raise ValueError(text)
    return float(cell)


def decode(data: bytes, where: str, what: str) -> str:
    """UTF-8 text (a BOM is dropped); UTF-16 and stray bytes are refused naming the line."""
    if data[:2] in (b"\xff\xfe", b"\xfe\xff"):
        raise KesclError(f"{where} is UTF-16 text; save {what} as UTF-8 (or ASCII).")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise KesclError(f"{where} line {line}: byte 0x{data[exc.start]:02x} is not UTF-8 text; save "
                         f"{what} as UTF-8 (or ASCII).") from None


def read_text(path, what: str, limit: int = MAX_TEXT_BYTES) -> str:
    """A bounded, decoded text file (``-``: standard input)."""
    if str(path) == "-":
        data = sys.stdin.buffer.read(limit + 1)
        if len(data) > limit:
            raise KesclError(f"stdin holds more than {limit / 2**20:g} MiB, the most kescl reads as {what}.")
        return decode(data, "stdin", what)
    return decode(read_bounded(path, limit, what), str(path), what)


def csv_rows(text: str, where: str):
    """(line number, cells) for each CSV record, with the reader's errors as sentences."""
    reader = csv.reader(io.StringIO(text, newline=""))
    first = True
    while True:
        try:
            row = next(reader)
        except StopIteration:
            return
        except csv.Error as exc:
            if "field limit" in str(exc):
                raise KesclError(f"{where} line {reader.line_num}: a cell longer than "
                                 f"{csv.field_size_limit():,} characters; a CSV cell holds one number or "
                                 f"column name.") from None
            raise KesclError(f"{where} line {reader.line_num}: not readable as CSV ({exc}).") from None
        long = next((c for c in row if len(c) > MAX_CELL_CHARS), None)
        if long is not None:
            raise KesclError(f"{where} line {reader.line_num}: a cell of {len(long):,} characters; a CSV "
                             f"cell holds one number or column name.")
        if first and len(row) == 1 and any(d in row[0] for d in ";\t|"):
            sep = next(d for d in ";\t|" if d in row[0])
            raise KesclError(f"{where} line {reader.line_num}: the columns seem separated by "
                             f"{'a tab' if sep == chr(9) else repr(sep)}; kescl reads comma-separated "
                             f"files (save it with ',' as the delimiter).")
        if row:
            first = False
        yield reader.line_num, row


def csv_records(text: str, where: str):
    """(line number, cells) of the records of a kescl CSV (formats/capture.md, "Plain CSV"):
    blank lines and lines starting with ``#`` are skipped. The one rule for every CSV kescl
    reads (import-csv's samples, eval's directions)."""
    for line, row in csv_rows(text, where):
        if row and not row[0].lstrip().startswith("#") and any(c.strip() for c in row):
            yield line, row


def csv_header(records, where: str, needs: str):
    """The first record of ``csv_records`` (line number, cells): the header, or one sentence
    when the CSV has none."""
    try:
        return next(records)
    except StopIteration:
        raise KesclError(f"{where}: the CSV is empty; it needs a header line with {needs}.") from None
