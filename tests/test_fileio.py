"""The overwrite policy and atomic writes (kescl.fileio) on real files and filesystems."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from fsfaults import read_only_folder, small_disk
from kescl.errors import KesclError
from kescl.fileio import atomic_path, atomic_write, check_outputs, commit_together, read_bounded


def test_existing_output_needs_force(tmp_path):
    out = tmp_path / "o.txt"
    check_outputs([out], [])                                     # absent: fine
    out.write_text("x")
    with pytest.raises(KesclError, match="o.txt already exists; .* --force"):
        check_outputs([out], [])
    assert check_outputs([out], [], force=True) == [out]


@pytest.mark.parametrize("how", ["same", "relative", "symlink", "hardlink", "journal", "lock"])
def test_an_input_is_never_an_output_even_with_force(tmp_path, how, monkeypatch):
    src = tmp_path / "in.capture"
    src.write_text("data")
    monkeypatch.chdir(tmp_path)
    out = {"same": src, "relative": "./sub/../in.capture", "symlink": tmp_path / "link",
           "hardlink": tmp_path / "hard", "journal": tmp_path / "in.capture.journal",
           "lock": tmp_path / "in.capture.lock"}[how]
    (tmp_path / "sub").mkdir()
    if how == "symlink":
        os.symlink(src, out)
    if how == "hardlink":
        os.link(src, out)
    with pytest.raises(KesclError, match="refusing to write .*in.capture"):
        check_outputs([out], [src], force=True)
    assert src.read_text() == "data"


def test_outputs_named_twice_or_folders_are_refused(tmp_path):
    with pytest.raises(KesclError, match="two of this command's outputs"):
        check_outputs([tmp_path / "a.png", tmp_path / "x" / ".." / "a.png"], [])
    with pytest.raises(KesclError, match="is a folder"):
        check_outputs([tmp_path], [], force=True)


def test_a_247_character_output_name_gets_a_temporary_name(tmp_path):
    for name in ("a" * 247 + ".json", "b" * 255, "c" * 250 + ".usda"):
        with atomic_write(tmp_path / name, "w") as fh:
            fh.write("ok")
        assert (tmp_path / name).read_text() == "ok"
        with atomic_path(tmp_path / name) as tmp:
            assert len(tmp.name.encode()) <= 255 and tmp.parent == tmp_path
            tmp.write_text("again")
        assert (tmp_path / name).read_text() == "again"
    assert sorted(p.name[:1] for p in tmp_path.iterdir()) == ["a", "b", "c"]   # no temporary left


def test_commit_together_writes_all_or_nothing(tmp_path):
    a, b = tmp_path / "a.png", tmp_path / "b.exr"
    with pytest.raises(RuntimeError):
        with commit_together():
            with atomic_write(a) as fh:
                fh.write(b"png")
            assert not a.exists()                 # held back until the block ends
            raise RuntimeError("the EXR writer failed")
    assert list(tmp_path.iterdir()) == []
    with commit_together():
        with atomic_write(a) as fh:
            fh.write(b"png")
        with atomic_path(b) as tmp:
            tmp.write_bytes(b"exr")
    assert a.read_bytes() == b"png" and b.read_bytes() == b"exr"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png", "b.exr"]


def _write_fails(path, *fragments):
    with pytest.raises(KesclError) as info:
        with atomic_write(path, "w") as fh:
            fh.write("x" * 200_000)
    text = str(info.value)
    assert text.startswith(f"cannot write {path}: ") and ".tmp" not in text, text
    for f in fragments:
        assert f in text, text
    return text


def test_filesystem_errors_are_one_sentence_naming_the_output(tmp_path):
    (tmp_path / "file").write_text("x")
    _write_fails(tmp_path / "file" / "out.json", "not a folder")
    _write_fails(tmp_path / ("n" * 256), "name is too long")
    with read_only_folder(tmp_path) as ro:
        if os.geteuid() == 0:
            _write_fails(ro / "out.json", "read-only")
        else:
            _write_fails(ro / "out.json", "permission denied")
        assert list(ro.iterdir()) == []


def test_a_full_disk_is_a_sentence_and_leaves_nothing(tmp_path):
    with small_disk(tmp_path, 64) as disk:
        if disk is not None:
            _write_fails(disk / "big.json", "disk is full")
            assert list(disk.iterdir()) == []
            return
    # Without root: the same path through the process's file-size limit, in a child process.
    code = ("import resource, sys; resource.setrlimit(resource.RLIMIT_FSIZE, (65536, 65536))\n"
            "from kescl.fileio import atomic_write\nfrom kescl.errors import KesclError\n"
            "try:\n    with atomic_write(sys.argv[1], 'w') as fh: fh.write('x' * 200000)\n"
            "except KesclError as e: print(e)\n")
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "big.json")], capture_output=True,
                         text=True, check=True).stdout
    assert "cannot write" in out and "size" in out and list(tmp_path.iterdir()) == []


def test_bounded_reads_refuse_folders_devices_and_big_files(tmp_path):
    with pytest.raises(KesclError, match="is a folder"):
        read_bounded(tmp_path, 100, "a plan file")
    with pytest.raises(KesclError, match="not a regular file"):
        read_bounded("/dev/zero", 100, "a model file")
    big = tmp_path / "big.json"
    big.write_bytes(b" " * 101)
    with pytest.raises(KesclError, match="big.json is larger than 100 bytes"):
        read_bounded(big, 100, "a model file")
    assert read_bounded(big, 101, "a model file") == b" " * 101
