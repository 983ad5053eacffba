"""A missing optional dependency (an extra of pyproject.toml not installed) stops a command
with one line that names the extra and the pip command, exit status 2, nothing written.

The extras are installed here, so each test hides one module from the import system
(``sys.modules[name] = None``: ``import`` then raises ModuleNotFoundError and
``importlib.util.find_spec`` finds nothing), as a core-only install would.
"""

from __future__ import annotations

import sys

import pytest

from elastocal.cli import main


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "Traceback" not in err[0] and "internal error" not in err[0]
    return err[0]


@pytest.fixture
def hide(monkeypatch):
    def hide(*modules):
        for m in modules:
            monkeypatch.setitem(sys.modules, m, None)
    return hide


def test_vision_without_opencv(hide, tmp_path, capsys):
    hide("cv2")
    out = tmp_path / "poses_cam.csv"
    assert main(["vision", "--dataset", str(tmp_path), "--out", str(out)]) == 2
    line = _one_line(capsys)
    assert line == ("elastocal vision: error: this command needs the vision extra (cv2 is not "
                    "installed): pip install 'elastocal[vision]'")
    assert not out.exists()


@pytest.mark.parametrize("argv", [["synth", "--out", "{out}"], ["demo", "--out", "{out}"]])
def test_synthetic_world_without_opencv(hide, tmp_path, capsys, argv):
    hide("cv2")
    out = tmp_path / "ds"
    assert main([a.format(out=out) for a in argv]) == 2
    line = _one_line(capsys)
    assert "needs the synth extra (cv2 is not installed): pip install 'elastocal[synth]'" in line
    assert not out.exists()


def test_dask_scheduler_without_distributed(hide, tmp_path, capsys):
    hide("distributed", "dask")
    out = tmp_path / "run"
    assert main(["run", "--dataset", str(tmp_path), "--out", str(out),
                 "--scheduler", "tcp://127.0.0.1:8786"]) == 2
    line = _one_line(capsys)
    assert line.endswith("--scheduler tcp://127.0.0.1:8786 needs the dask extra (distributed is "
                         "not installed): pip install 'elastocal[dask]'")
    assert not out.exists()


def test_an_unchecked_import_is_one_line_too(hide, tmp_path, capsys, monkeypatch):
    # the up-front check is bypassed: the import deep inside vision fails, and the command
    # line still turns it into the same one line (exit 2), not an internal error
    from vision.camera import paper_camera

    monkeypatch.setattr("calib.utils.extras.is_installed", lambda module: True)
    hide("cv2")
    (tmp_path / "images" / "c01").mkdir(parents=True)
    (tmp_path / "images" / "c01" / "0001.png").write_bytes(b"not decoded")
    paper_camera().save(tmp_path / "camera.json")
    out = tmp_path / "poses_cam.csv"
    assert main(["vision", "--images", str(tmp_path / "images"), "--camera",
                 str(tmp_path / "camera.json"), "--workers", "1", "--out", str(out)]) == 2
    assert "needs the vision extra (cv2 is not installed)" in _one_line(capsys)
    assert not out.exists()
