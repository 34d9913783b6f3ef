"""The one atomic writer: every file of a job, or none; old files survive a failed job."""

import os

import pytest

from mechhw.files.atomic import write_all
from mechhw.files.toml import dumps_toml, read_toml
from mechhw.errors import InputError


def test_all_files_written_in_new_directories(tmp_path):
    files = {tmp_path / "a" / "b" / "x.txt": b"one", tmp_path / "a" / "y.bin": bytes(range(256))}
    assert write_all(files) == list(files)
    for p, data in files.items():
        assert p.read_bytes() == data
    assert sorted(os.listdir(tmp_path / "a")) == ["b", "y.bin"]  # no temporary left


def test_a_failing_file_leaves_the_old_outputs_and_nothing_new(tmp_path):
    old = tmp_path / "old.txt"
    old.write_bytes(b"previous run")
    blocker = tmp_path / "dir.txt"
    blocker.mkdir()
    (blocker / "inside").write_text("keeps the directory non-empty, so no rename can replace it")
    with pytest.raises(OSError):
        write_all({old: b"new run", tmp_path / "fresh.txt": b"new", blocker: b"cannot replace a directory"})
    assert old.read_bytes() == b"previous run"
    assert sorted(os.listdir(tmp_path)) == ["dir.txt", "old.txt"]


def test_a_failing_first_file_creates_no_directory(tmp_path):
    (tmp_path / "f").write_text("a file where a directory is wanted")
    with pytest.raises(OSError):
        write_all({tmp_path / "new" / "a.txt": b"1", tmp_path / "f" / "b.txt": b"2"})
    assert sorted(os.listdir(tmp_path)) == ["f"]


def test_toml_reader_names_the_file(tmp_path):
    p = tmp_path / "x.toml"
    p.write_text(dumps_toml({"format": 1, "a": {"b": [1.5, 2.0]}}))
    assert read_toml(p) == {"format": 1, "a": {"b": [1.5, 2.0]}}
    p.write_text("a = [1,\n")
    with pytest.raises(InputError, match="x.toml: TOML syntax error"):
        read_toml(p)
    with pytest.raises(InputError, match="no such file"):
        read_toml(tmp_path / "missing.toml")


def test_a_rename_failing_part_way_restores_what_was_replaced(tmp_path, monkeypatch):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_bytes(b"old a")
    real = os.replace

    def flaky(src, dst):
        if str(dst) == str(b):
            raise OSError("disk full")
        return real(src, dst)

    monkeypatch.setattr(os, "replace", flaky)
    with pytest.raises(OSError, match="disk full"):
        write_all({a: b"new a", b: b"new b"})
    assert a.read_bytes() == b"old a"
    assert sorted(os.listdir(tmp_path)) == ["a.txt"]
