"""Bad input stops with one sentence naming the file and the field or line, never a traceback;
a write that the filesystem refuses is one sentence naming the output and leaves nothing behind."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from fsfaults import read_only_folder, small_disk
from kescl.cli import main
from kescl.presets import example_text

CSV = "theta_i,phi_i,theta_o,phi_o,r,g,b\n45,0,45,180,0.5,0.4,0.3\n30,90,60,270,0.2,0.2,0.1\n"


def run(*args, input=None):
    return CliRunner().invoke(main, [str(a) for a in args], input=input)


def sentence(result, *fragments):
    assert result.exit_code == 1, result.output
    text = result.output.strip().splitlines()[-1]
    assert text.startswith("kescl: error: ") and "Traceback" not in result.output, result.output
    for f in fragments:
        assert f in text, text
    return text


@pytest.fixture
def capture(tmp_path):
    (tmp_path / "in.csv").write_text(CSV)
    assert run("import-csv", tmp_path / "in.csv", "-o", tmp_path / "c.capture").exit_code == 0
    return tmp_path / "c.capture"


# --- model files -------------------------------------------------------------------------------

@pytest.mark.parametrize("text, fragments", [
    ('{"model": ["ggx-aniso"]}', ["field 'model'", "must be a string, not a list"]),
    ('{"model": "ggx-aniso", "params": {"alpha_x": "0.2"}}', ["params.alpha_x", 'not "0.2"']),
    ('{"model": "ggx-aniso", "params": {"alpha_x": true}}', ["params.alpha_x", "not true"]),
    ('{"model": "ggx-aniso", "params": {"diffuse": [0.1, false, 0.1]}}', ["params.diffuse[1]"]),
    ('{"model": "kes", "params": {"rho_0": "1,2"}}', ["params.rho_0", "must be a list"]),
    ('{"model": "ggx-aniso", "version": true}', ["field 'version'", "integer"]),
    ("[" * 100_000, ["nests too deeply"]),
    ('{"model": "ggx-aniso", "params": {"alpha_x": 0.2}}\x00', ["not valid JSON"]),
    ("\ufeff{}".encode("utf-16").decode("latin-1"), ["not a text (JSON) model file"]),
])
def test_bad_model_files_are_one_sentence(tmp_path, text, fragments):
    bad = tmp_path / "bad.json"
    bad.write_text(text, encoding="latin-1")
    for args in (["info", bad], ["tabulate", bad, "-o", tmp_path / "t.binary"],
                 ["render", bad, "-o", tmp_path / "r.png", "--width", "8"]):
        sentence(run(*args), str(bad), *fragments)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.json"]


def test_model_reads_are_bounded(tmp_path):
    big = tmp_path / "big.json"
    with open(big, "w") as fh:
        fh.write('{"model": "ggx-aniso", "provenance": {"pad": "')
        fh.truncate(17 * 2**20)                                    # sparse: no disk needed
    sentence(run("info", big), str(big), "larger than 16 MiB")
    sentence(run("tabulate", "/dev/zero", "-o", tmp_path / "t.binary"), "/dev/zero", "not a regular file")


# --- capture headers ---------------------------------------------------------------------------

def _edit_header(capture, key, value):
    lines = capture.read_text().split("\n")
    k = next(i for i, line in enumerate(lines) if line.startswith(f'#  "{key}"'))
    lines[k] = f"#  {json.dumps(key)}: {json.dumps(value)}" + ("," if lines[k].endswith(",") else "")
    capture.write_text("\n".join(lines))


@pytest.mark.parametrize("key, value, fragments", [
    ("source", "KESCL VOGM-4", ["field 'source'", "must be an object"]),
    ("channels", "3", ["field 'channels'"]),
    ("n_samples", 0, ["field 'n_samples'", "at least 1"]),
])
def test_bad_capture_headers_are_one_sentence(capture, key, value, fragments):
    _edit_header(capture, key, value)
    for cmd in (["info", capture], ["export-csv", capture, "-o", capture.with_suffix(".out.csv")]):
        sentence(run(*cmd), str(capture), *fragments)


def test_a_device_header_that_is_a_string_is_refused(capture):
    text = capture.read_text().replace('#  "channels": 3,', '#  "channels": 3,\n#  "device": "KESCL VOGM-4",')
    capture.write_text(text)
    sentence(run("info", capture), str(capture), "field 'device'", "must be an object")


# --- CSVs and plans ----------------------------------------------------------------------------

@pytest.mark.parametrize("data, fragments", [
    (CSV.replace("0.5", "0.5\xe9").encode("latin-1"), ["line 2", "byte 0xe9 is not UTF-8"]),
    (CSV.encode("utf-16"), ["UTF-16"]),
    (CSV.replace("0.5", "0" * 200_000).encode(), ["line 2", "a cell longer than 131,072 characters"]),
    (CSV.replace("0.5", "0" * 2_000).encode(), ["line 2", "2,000 characters"]),
    (CSV.replace(",", ";").encode(), ["line 1", "separated by ';'", "','"]),
    (CSV.replace(",", "\t").encode(), ["line 1", "separated by a tab"]),
    (CSV.replace("45,0,45,180", "45,0,45,1_80").encode(), ["line 2", "'1_80' is not a number"]),
    (CSV.replace("45,0,45,180", '45,0,"45,180').encode(), ["line"]),
])
def test_bad_csvs_are_one_sentence_for_import_and_eval(tmp_path, data, fragments):
    bad = tmp_path / "bad.csv"
    bad.write_bytes(data)
    model = tmp_path / "m.json"
    model.write_text(example_text("ggx-aniso.json"))
    sentence(run("import-csv", bad, "-o", tmp_path / "x.capture"), str(bad), *fragments)
    sentence(run("eval", model, "--csv", bad, "-o", tmp_path / "e.csv"), str(bad), *fragments)
    sentence(run("eval", model, "--csv", "-", "-o", tmp_path / "e.csv", input=data), "stdin")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.csv", "m.json"]


COMMENTED_CSV = ("\ufeff# exported by another goniometer\n\n# columns:\nTheta_i,PHI_I,theta_o,phi_o,r,g,b\n"
                 "45,0,45,180,0.5,0.4,0.3\n# a note between rows\n\n30,90,60,270,0.2,0.2,0.1\n")


def test_import_and_eval_read_one_csv_layout(tmp_path):
    """One record rule (formats/capture.md, "Plain CSV"): a BOM, blank lines and '#' lines
    skipped, column names in any case; the line numbers of errors are the file's own."""
    from kescl.capture.file import read_capture

    data = tmp_path / "in.csv"
    data.write_text(COMMENTED_CSV, encoding="utf-8")
    model = tmp_path / "m.json"
    model.write_text(example_text("ggx-aniso.json"))
    assert run("import-csv", data, "-o", tmp_path / "c.capture").exit_code == 0
    r = run("eval", model, "--csv", data, "-o", tmp_path / "e.csv")
    assert r.exit_code == 0, r.output
    echoed = [line.split(",") for line in (tmp_path / "e.csv").read_text().splitlines()]
    assert echoed[0][:4] == ["Theta_i", "PHI_I", "theta_o", "phi_o"] and len(echoed) == 3
    cap = read_capture(tmp_path / "c.capture")
    assert [[float(x) for x in row[:4]] for row in echoed[1:]] == \
        [[cap.theta_i[k], cap.phi_i[k], cap.theta_o[k], cap.phi_o[k]] for k in range(2)]
    bad = tmp_path / "bad.csv"
    bad.write_text(COMMENTED_CSV.replace("30,90,60", "30,ninety,60"), encoding="utf-8")
    sentence(run("import-csv", bad, "-o", tmp_path / "x.capture"), str(bad), "line 8", "'ninety'")
    sentence(run("eval", model, "--csv", bad, "-o", tmp_path / "x.csv"), str(bad), "line 8", "'ninety'")


@pytest.mark.parametrize("make, fragments", [
    (lambda p: p.mkdir(), ["is a folder"]),
    (lambda p: p.write_bytes(b"45 0 45 180\n30 0 30 1_80\n"), ["line 2", "not a number"]),
    (lambda p: p.write_bytes(b"45 0 45 180\n30 0 30 18\xe90\n"), ["line 2", "not UTF-8"]),
    (lambda p: p.write_bytes("45 0 45 180\n".encode("utf-16")), ["UTF-16"]),
])
def test_bad_plans_are_one_sentence(tmp_path, make, fragments):
    plan = tmp_path / "p.plan"
    make(plan)
    sentence(run("capture", "--port", "sim", "--plan", plan, "-o", tmp_path / "x.capture"), str(plan),
             *fragments)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.plan"]


# --- outputs the filesystem refuses ------------------------------------------------------------

def _writers(src, out_dir):
    """(command, outputs) for writers that run in a second; ``out_dir`` is where they must fail."""
    m, c, d = src / "m.json", src / "c.capture", src / "d.csv"
    return [
        (["import-csv", src / "in.csv", "-o", out_dir / "x.capture"]),
        (["export-csv", c, "-o", out_dir / "x.csv"]),
        (["eval", m, "--csv", d, "-o", out_dir / "e.csv"]),
        (["render", m, "-o", out_dir / "r.png", "--width", "8"]),
        (["render", m, "-o", src / "r.png", "--exr", out_dir / "r.exr", "--width", "8"]),
        (["export-usd", m, "-o", out_dir / "m.usda", "--tables", "none"]),
    ]


@pytest.fixture
def sources(tmp_path, capture):
    (tmp_path / "m.json").write_text(example_text("ggx-aniso.json"))
    (tmp_path / "d.csv").write_text("theta_i,phi_i,theta_o,phi_o\n45,0,45,180\n")
    return tmp_path


def _check_writers_fail(sources, out_dir, why):
    before = sorted(p.name for p in sources.iterdir())
    for args in _writers(sources, out_dir):
        r = run(*args)
        target = next(a for a in args if str(a).startswith(str(out_dir)))
        text = sentence(r, f"cannot write {target}: {why}")
        assert ".tmp" not in text and len(r.output.strip().splitlines()) <= 3, r.output
        assert sorted(p.name for p in sources.iterdir()) == before, args     # render --exr: no r.png


def test_writers_on_a_read_only_filesystem(sources):
    with read_only_folder(sources) as ro:
        _check_writers_fail(sources, ro, "the filesystem is read-only")
        assert list(ro.iterdir()) == []
        # refused before the work (a fit is not lost at its end)
        sentence(run("fit", sources / "c.capture", "--model", "ggx-aniso", "-o", ro / "f.json"),
                 f"cannot write {ro / 'f.json'}: the filesystem is read-only")


def test_writers_whose_folder_is_a_file(sources):
    (sources / "afile").write_text("x")
    _check_writers_fail(sources, sources / "afile", "a part of its folder path is a file")


def test_writers_on_a_full_disk(sources):
    with small_disk(sources, 16) as disk:
        if disk is None:
            pytest.skip("needs root to mount a 16 KiB tmpfs (test_fileio covers RLIMIT_FSIZE)")
        (disk / "filler").write_bytes(b"\0" * (16 * 1024))   # tmpfs refuses the last bytes quietly
        fill(disk)
        _check_writers_fail(sources, disk, "the disk is full")
        assert [p.name for p in disk.iterdir()] == ["filler"]


def fill(folder):
    from fsfaults import fill as _fill
    _fill(folder)


def test_a_247_character_output_name_works(sources):
    out = sources / ("n" * 247 + ".csv")
    r = run("export-csv", sources / "c.capture", "-o", out)
    assert r.exit_code == 0, r.output and out.exists()


@pytest.mark.slow
def test_export_usd_leaves_no_table_when_the_layer_fails(sources):
    # USD cannot Export a .usdz layer: the MERL table is made first and must not be left behind.
    out = sources / "out"
    r = run("export-usd", sources / "m.json", "-o", out / "x.usdz", "--tables", "merl")
    sentence(r, f"cannot write {out / 'x.usdz'}")
    assert not out.exists() or list(out.iterdir()) == []
