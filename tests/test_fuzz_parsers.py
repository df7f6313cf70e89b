"""Property-based fuzzing of the parsers of model files, capture files, journals, CSVs, plans and
tables (MERL, anisotropic, EXR, RGL):
whatever the bytes, a parser returns a value or raises KesclError (one sentence), nothing else.

Seeds are the corpus's valid documents (tests/hostile); hypothesis mutates their
bytes and builds JSON documents field by field. About 15 s in all (100 examples each).
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hostile import kescl_formats as K
from kescl.capture.file import import_csv, read_capture
from kescl.capture.journal import Journal
from kescl.capture.plans import read_plan_file
from kescl.errors import KesclError
from kescl.io.dirs_csv import read_direction_csv
from kescl.models import load_model, model_from_dict

FUZZ = settings(max_examples=100, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])

json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-2**70, 2**70) | st.floats(allow_nan=True) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12)


@st.composite
def mutated(draw, seed: bytes):
    """``seed`` with a few bytes replaced, inserted or deleted, or cut short."""
    data = bytearray(seed)
    for _ in range(draw(st.integers(1, 4))):
        if not data:
            break
        k = draw(st.integers(0, len(data) - 1))
        op = draw(st.sampled_from(["replace", "insert", "delete", "cut"]))
        byte = draw(st.sampled_from(list(b'0 9-.e,;"\n#*[]{}\x00\xe9\xff') + [draw(st.integers(0, 255))]))
        if op == "replace":
            data[k] = byte
        elif op == "insert":
            data.insert(k, byte)
        elif op == "delete":
            del data[k]
        else:
            del data[k:]
    return bytes(data)


def _parse(path: Path, data: bytes, parse):
    path.write_bytes(data)
    try:
        parse(path)
    except KesclError as exc:
        text = str(exc)
        assert text and "\n" not in text.strip(), text


TABLES = K.model_tables()
GOOD_MODEL = json.dumps(K.valid_model("kes", TABLES["kes"])).encode()


@FUZZ
@given(name=st.sampled_from(sorted(TABLES)), params=st.dictionaries(
    st.sampled_from(sorted({p["name"] for ps in TABLES.values() for p in ps}) + ["x"]), json_values, max_size=5),
    extra=st.dictionaries(st.sampled_from(["format", "version", "model", "provenance"]), json_values,
                          max_size=2))
def test_model_documents(name, params, extra):
    try:
        model_from_dict({"model": name, "params": params, **extra}, "fuzz.json")
    except KesclError:
        pass


@FUZZ
@given(data=mutated(GOOD_MODEL))
def test_model_files(data):
    with tempfile.TemporaryDirectory() as d:
        _parse(Path(d) / "m.json", data, load_model)


ROWS = K.capture_rows(measured=True)
GOOD_CAPTURE = K.capture_text(K.capture_header(ROWS, True), K.MEASURED, ROWS).encode()


@FUZZ
@given(data=mutated(GOOD_CAPTURE))
def test_capture_files(data):
    with tempfile.TemporaryDirectory() as d:
        _parse(Path(d) / "c.capture", data, read_capture)


@FUZZ
@given(key=st.sampled_from(sorted(K.capture_header(ROWS, True))), value=json_values)
def test_capture_header_values(key, value):
    header = {**K.capture_header(ROWS, True), key: value}
    with tempfile.TemporaryDirectory() as d:
        _parse(Path(d) / "c.capture", K.capture_text(header, K.MEASURED, ROWS).encode(), read_capture)


RECORDS = K.journal_records()
GOOD_JOURNAL = b"".join(K.journal_line(r) for r in RECORDS)


@FUZZ
@given(data=mutated(GOOD_JOURNAL))
def test_journal_bytes(data):
    with tempfile.TemporaryDirectory() as d:
        _parse(Path(d) / "c.capture.journal", data, lambda p: Journal.open(p).close())


@FUZZ
@given(k=st.integers(0, len(RECORDS) - 1), key=st.text(max_size=12) | st.sampled_from(
    sorted({key for r in RECORDS for key in r})), value=json_values)
def test_journal_records_with_good_checksums(k, key, value):
    records = [dict(r) for r in RECORDS]
    records[k][key] = value
    with tempfile.TemporaryDirectory() as d:
        _parse(Path(d) / "c.capture.journal", b"".join(K.journal_line(r) for r in records),
               lambda p: Journal.open(p).close())


@FUZZ
@given(data=mutated(K.SAMPLES_CSV.encode()))
def test_sample_and_direction_csvs(data):
    with tempfile.TemporaryDirectory() as d:
        _parse(Path(d) / "x.csv", data, lambda p: import_csv(p, Path(d) / "out.capture"))
        _parse(Path(d) / "y.csv", data, read_direction_csv)


@FUZZ
@given(cells=st.lists(st.lists(st.text(max_size=6), min_size=1, max_size=8), min_size=1, max_size=5))
def test_csv_cells(cells):
    text = "theta_i,phi_i,theta_o,phi_o,r,g,b\n" + "\n".join(",".join(row) for row in cells) + "\n"
    with tempfile.TemporaryDirectory() as d:
        _parse(Path(d) / "x.csv", text.encode("utf-8", "surrogatepass"),
               lambda p: import_csv(p, Path(d) / "out.capture"))


@FUZZ
@given(data=mutated(K.PLAN.encode()) | st.lists(st.text(max_size=30), max_size=6).map(
    lambda lines: "\n".join(lines).encode("utf-8", "surrogatepass")))
def test_plan_files(data):
    with tempfile.TemporaryDirectory() as d:
        _parse(Path(d) / "p.plan", data, read_plan_file)


# --- table files (tests/hostile/kescl_tables.py builds the seeds from the specs) ----------------

from hostile import kescl_tables as T  # noqa: E402
from kescl.io.registry import read_table  # noqa: E402
from kescl.io.rgl import read_rgl  # noqa: E402

TABLE_SEEDS = {"t.binary": T.merl_bytes(T.MERL_SMALL), "t.bsdf": T.aniso_bytes(T.ANISO_SMALL),
               "t.exr": T.exr_bytes(T.table_header("anisotropic", T.EXR_ANISO), T.table_pixels(T.EXR_ANISO))}


@FUZZ
@given(name=st.sampled_from(sorted(TABLE_SEEDS)), data=st.data())
def test_table_files(name, data):
    seed = TABLE_SEEDS[name]      # the whole file, or its header (where the sizes are) more often
    bytes_ = data.draw(mutated(seed) | mutated(seed[:64]).map(lambda head: head + seed[64:]))
    with tempfile.TemporaryDirectory() as d:
        _parse(Path(d) / name, bytes_, read_table)


@FUZZ
@given(data=mutated(T.tensor_bytes(T.rgl_fields())))
def test_rgl_files(data):
    with tempfile.TemporaryDirectory() as d:
        _parse(Path(d) / "t.rgl.bsdf", data, read_rgl)
