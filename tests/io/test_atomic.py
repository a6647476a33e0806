"""Atomic writes: the file appears whole under its name, or not at all."""

import json

import pytest

from icemap.io.atomic import atomic_path, write_json, write_text


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "table.csv"
    path.write_text("old\n")
    with pytest.raises(RuntimeError):
        with atomic_path(path) as tmp:
            tmp.write_text("half a ta")
            raise RuntimeError("the machine stops")
    assert path.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["table.csv"]


def test_writes_replace_the_file(tmp_path):
    write_text(tmp_path / "a.txt", "one\r\ntwo\n", newline="")
    assert (tmp_path / "a.txt").read_bytes() == b"one\r\ntwo\n"
    write_json(tmp_path / "a.json", {"n": 1, "when": tmp_path}, indent=1, newline=True)
    text = (tmp_path / "a.json").read_text()
    assert text.endswith("}\n") and json.loads(text) == {"n": 1, "when": str(tmp_path)}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "a.txt"]
