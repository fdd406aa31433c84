"""Atomic writes: a failed or interrupted write leaves the previous file whole."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gprl.atomic import write_atomically, write_json_atomically, write_text_atomically


def test_a_write_that_fails_half_way_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    target = write_text_atomically(tmp_path / "front.json", "old")

    def half_then_fail(temporary: str) -> None:
        Path(temporary).write_text("new but only ha")
        raise KeyboardInterrupt  # also an interrupt, not only an exception

    with pytest.raises(KeyboardInterrupt):
        write_atomically(target, half_then_fail)
    assert target.read_text() == "old"
    assert sorted(path.name for path in tmp_path.iterdir()) == ["front.json"]


def test_a_successful_write_replaces_the_file(tmp_path):
    target = write_text_atomically(tmp_path / "table.csv", "a\n1\n")
    write_atomically(target, lambda temporary: Path(temporary).write_text("a\n2\n"))
    assert target.read_text() == "a\n2\n"


def test_json_is_written_into_a_new_directory_with_nan_kept(tmp_path):
    target = write_json_atomically(tmp_path / "run" / "config.json", {"value": float("nan"), "n": 3})
    loaded = json.loads(target.read_text())
    assert loaded["n"] == 3 and loaded["value"] != loaded["value"]


def test_atomic_files_get_the_permissions_of_any_other_new_file(tmp_path):
    import os

    previous = os.umask(0o022)
    try:
        target = write_text_atomically(tmp_path / "front.json", "{}")
        plain = tmp_path / "plain.txt"
        plain.write_text("x")
    finally:
        os.umask(previous)
    assert target.stat().st_mode & 0o777 == plain.stat().st_mode & 0o777 == 0o644
