"""interfuser_lite.atomic: the target is replaced whole, or left as it was."""
from __future__ import annotations

import pytest

from interfuser_lite import atomic


def test_write_text_bytes_copy_replace_whole_files(tmp_path):
    target = tmp_path / "a.json"
    assert atomic.write_text(target, "one") == target and target.read_text() == "one"
    atomic.write_bytes(target, b"two")
    assert target.read_bytes() == b"two"
    atomic.copy_file(tmp_path / "b.json", target)
    assert (tmp_path / "b.json").read_bytes() == b"two"
    assert not list(tmp_path.glob("*.tmp*"))


def test_an_error_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "a.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic.atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("killed")
    assert target.read_text() == "old" and not list(tmp_path.glob("*.tmp*"))


def test_temporary_names():
    assert atomic.temp_path("x/m.json").name == "m.json.tmp"
    assert atomic.temp_path("x/a.gif", keep_suffix=True).name == "a.tmp.gif"
