"""Files written whole or not at all, and strict JSON."""

from __future__ import annotations

import errno
import json
import math

import numpy as np
import pytest

from workbench.files import WriteError, strict_json, write_text_atomically, written_atomically


def test_strict_json_writes_non_finite_numbers_as_null():
    data = {"nan": math.nan, "inf": np.float64(np.inf), "a": np.arange(2), "t": (1.5, -math.inf)}
    text = strict_json(data)
    assert json.loads(text) == {"nan": None, "inf": None, "a": [0, 1], "t": [1.5, None]}
    assert "NaN" not in text and "Infinity" not in text


def test_a_write_that_fails_leaves_nothing_and_names_the_file(tmp_path):
    target = tmp_path / "report.json"
    with pytest.raises(WriteError) as failed, written_atomically(target) as partial:
        partial.write_text("half a rep")
        raise OSError(errno.ENOSPC, "No space left on device")
    assert str(failed.value) == f"{target}: cannot be written (No space left on device)"
    assert list(tmp_path.iterdir()) == []


def test_a_write_replaces_the_file_whole(tmp_path):
    target = tmp_path / "report.json"
    target.write_text("old")
    write_text_atomically(target, "new")
    assert target.read_text() == "new"
    assert [path.name for path in tmp_path.iterdir()] == ["report.json"]
