"""calib.utils.outputs: an output folder replaces only what its marker lists; a crash leaves the
previous output; refusals are InputErrors naming the folder."""

from __future__ import annotations

import json

import pytest

from calib.utils.errors import InputError
from calib.utils.outputs import (
    MARKER_NAME,
    check_output_file,
    dataset_parts,
    output_directory,
    prepare_output_dir,
    read_marker,
)


def _write(folder, files: dict):
    for name, text in files.items():
        p = folder / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)


def _listing(folder):
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def test_a_new_folder_appears_complete_or_not_at_all(tmp_path):
    out = tmp_path / "new" / "out"
    with pytest.raises(RuntimeError), output_directory(out, "lab") as tmp:
        _write(tmp, {"a.txt": "1"})
        raise RuntimeError("interrupted")
    assert not out.exists() and list((tmp_path / "new").iterdir()) == []
    with output_directory(out, "lab") as tmp:
        _write(tmp, {"a.txt": "1", "sub/b.txt": "2"})
    assert _listing(out) == [MARKER_NAME, "a.txt", "sub", "sub/b.txt"]
    assert read_marker(out)["entries"] == ["a.txt", "sub"]


def test_a_rerun_replaces_its_entries_removes_its_stale_ones_and_keeps_the_users(tmp_path):
    out = tmp_path / "out"
    with output_directory(out, "diagnose") as tmp:
        _write(tmp, {"a.png": "old", "stale.png": "old", "views/x.png": "old"})
    _write(out, {"notes.md": "mine", "mine/keep.txt": "mine"})
    with output_directory(out, "diagnose") as tmp:
        _write(tmp, {"a.png": "new", "views/y.png": "new"})
    assert _listing(out) == [MARKER_NAME, "a.png", "mine", "mine/keep.txt", "notes.md",
                             "views", "views/y.png"]
    assert (out / "a.png").read_text() == "new" and (out / "notes.md").read_text() == "mine"
    assert read_marker(out)["entries"] == ["a.png", "views"]


def test_a_crash_while_writing_leaves_the_previous_output(tmp_path):
    out = tmp_path / "out"
    with output_directory(out, "lab") as tmp:
        _write(tmp, {"a.txt": "old"})
    with pytest.raises(RuntimeError), output_directory(out, "lab") as tmp:
        _write(tmp, {"a.txt": "new"})
        raise RuntimeError("interrupted")
    assert _listing(out) == [MARKER_NAME, "a.txt"] and (out / "a.txt").read_text() == "old"


def test_a_users_file_with_a_new_entry_name_is_never_replaced(tmp_path):
    out = tmp_path / "out"
    with output_directory(out, "lab") as tmp:
        _write(tmp, {"a.txt": "ours"})
    _write(out, {"b.txt": "the user's"})
    with pytest.raises(InputError, match="'b.txt', which 'elastocal lab' did not write"), \
            output_directory(out, "lab") as tmp:
        _write(tmp, {"a.txt": "new", "b.txt": "new"})
    assert (out / "b.txt").read_text() == "the user's" and (out / "a.txt").read_text() == "ours"
    assert _listing(out) == [MARKER_NAME, "a.txt", "b.txt"]  # no temporary folder left


@pytest.mark.parametrize("setup,kw,words", [
    ({"x.txt": "1"}, {}, "not empty"),
    ({MARKER_NAME: "{not json", "x.txt": "1"}, {}, "damaged"),
    ({MARKER_NAME: json.dumps({"format": "elastocal-output", "command": "lab",
                               "entries": ["../../etc"]}), "x": "1"}, {}, "damaged"),
    ({MARKER_NAME: json.dumps({"format": "elastocal-output", "command": "calibrate",
                               "entries": []}), "x": "1"}, {}, "elastocal calibrate"),
    ({MARKER_NAME: json.dumps({"format": "elastocal-output", "command": "lab",
                               "entries": ["x"]}), "x": "1"}, {"replace": False}, "--force"),
])
def test_refusals(tmp_path, setup, kw, words):
    out = tmp_path / "out"
    out.mkdir()
    _write(out, setup)
    with pytest.raises(InputError, match=words):
        prepare_output_dir(out, "lab", **kw)


def test_reuse_claims_a_new_folder_and_keeps_a_previous_one(tmp_path):
    out = tmp_path / "run"
    prepare_output_dir(out, "run", reuse=True).claim()
    assert read_marker(out)["command"] == "run"
    _write(out, {"vision/stage.json": "{}"})
    assert prepare_output_dir(out, "run", reuse=True).claim() == out
    assert (out / "vision" / "stage.json").is_file()


def test_an_input_inside_the_previous_output_is_not_replaced(tmp_path):
    out = tmp_path / "out"
    with output_directory(out, "lab") as tmp:
        _write(tmp, {"model.json": "{}"})
    _write(out, {"poses.csv": "mine"})
    prepare_output_dir(out, "lab", inputs=[out / "poses.csv"])  # the user's file: fine
    with pytest.raises(InputError, match="part of the previous output"):
        prepare_output_dir(out, "lab", inputs=[out / "model.json"])


def test_output_files_and_dataset_parts(tmp_path):
    ds = tmp_path / "ds"
    _write(ds, {"dataset.json": json.dumps({"camera": "cam/intrinsics.json"}),
                "cam/intrinsics.json": "{}", "images/c1/000.png": ""})
    parts = dataset_parts(ds)
    assert ds / "cam" / "intrinsics.json" in parts and ds / "images" in parts
    with pytest.raises(InputError, match="same file"):
        check_output_file(ds / "cam" / "intrinsics.json", parts)
    with pytest.raises(InputError, match="inside the input folder"):
        check_output_file(ds / "images" / "new.csv", parts)
    assert check_output_file(ds / "poses_cam.csv", parts) == ds / "poses_cam.csv"
