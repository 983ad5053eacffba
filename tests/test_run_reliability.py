"""Reliability of ``elastocal run`` (issue 10, items 3 and 5): interrupted runs, reverted
inputs, two runs on one folder, changed options, touched images, Ctrl-C on ``synth``.

The acceptance: whatever the signal (SIGINT to the process group as a terminal sends it,
SIGTERM, SIGKILL of the parent alone) and wherever it lands -- inside the vision stage's
pool map, after a stage wrote its files but before its commit, right after a commit --
the next run ends with the result of an uninterrupted run, and no worker process outlives
its parent by more than 2 s.

Runs are subprocesses of ``python -m elastocal run`` on a small synthetic dataset (40
configurations, one frame each, quarter-scale images, one payload: the fewest the model
lab accepts). They stop at a chosen point through the driver's test hook
(``ELASTOCAL_TEST_PAUSE_AT``, :mod:`pipeline.run`), and the test signals them there. The
reference is an uninterrupted run with the same options; results are compared file by
file with only the timings (and the run folder's own path) left out.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from proctree import OUTLIVE_S, alive, children, cmdline, still_running

from calib.utils.errors import InputError
from elastocal.cli import main
from pipeline import RunOptions, run_pipeline
from pipeline.options import STAGES
from pipeline.rundir import LEFTOVER
from pipeline.runlock import LOCK_NAME, RunLock

REPO = Path(__file__).resolve().parents[1]
#: generous bounds for a loaded machine (the runs take ~15 s of CPU each)
PAUSE_TIMEOUT_S, EXIT_TIMEOUT_S = 600, 120


def as_terminal_job() -> None:
    """``preexec_fn`` of the commands under test: Ctrl-C as a terminal's foreground job has
    it. A shell starts a background job (``pytest ... &``, a CI runner) with SIGINT
    ignored, the ignored disposition is inherited through exec, and Python then never
    raises KeyboardInterrupt -- the command would be right to go on, and the test wrong."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGQUIT, signal.SIG_DFL)
#: options of every run here: only the result method, two local workers
CLI_OPTIONS = ["--compare", "", "--workers", "2"]
OPTIONS = RunOptions(compare_methods=(), workers=2, quiet=True)
#: JSON keys that differ between two identical runs: timings, and the path of the poses
#: table a model was fitted to (inside the run folder). The dataset's path, where a file
#: names it, is replaced by "<dataset>" (the tests that copy the dataset).
VOLATILE = {"elapsed_s", "wall_s", "timings_s", "data_source"}


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    from synthetic_images.dataset import synthesize

    d = tmp_path_factory.mktemp("rel") / "ds"
    # the clean world's arm (the model's physics: on the lab world's, order 3 at one payload
    # leaves robust weights that do not settle) with 6 board pictures, so that the
    # intrinsics stage calibrates and is in the kill matrix like every other stage
    synthesize(d, configs=40, frames=1, loads_kg=(0.0,), validation=4, scale=0.25, seed=3,
               progress=False, workers=2, world_kind="clean", calibration_frames=6)
    return d


@pytest.fixture(scope="module")
def reference(dataset, tmp_path_factory) -> Path:
    """An uninterrupted run (a fresh process, as every run that is compared with it: the
    last digits of the classic hand-eye solvers' results, which nothing downstream uses,
    differ between a fresh process and this one after other tests ran in it)."""
    out = tmp_path_factory.mktemp("rel") / "reference"
    run = Run(dataset, out)
    assert run.wait() == 0, run.stderr()
    assert ran(out) == dict.fromkeys(STAGES, True)
    return out


# --------------------------------------------------------------------------- helpers
def _strip(obj, dataset: Path):
    if isinstance(obj, dict):
        return {k: _strip(v, dataset) for k, v in obj.items() if k not in VOLATILE}
    if isinstance(obj, list):
        return [_strip(v, dataset) for v in obj]
    if isinstance(obj, str):
        return obj.replace(str(dataset), "<dataset>")
    return obj


def differences(a, b, path: str = "") -> list[str]:
    """Where two :func:`results` differ (for the assertion messages)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return [d for k in sorted(set(a) | set(b), key=str)
                for d in differences(a.get(k), b.get(k), f"{path}/{k}")]
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in differences(x, y, f"{path}[{i}]")]
    return [] if a == b else [f"{path}: {str(a)[:80]} != {str(b)[:80]}"]


def results(out: Path, dataset: Path, stages=STAGES[:-1]) -> dict:
    """stage -> file -> content (JSON without VOLATILE keys) or SHA-256 (other files), for
    the files each committed stage lists in its stage.json (the report, which shows
    timings, is left out by default)."""
    out_ = {}
    for st in stages:
        meta = json.loads((out / st / "stage.json").read_text())
        out_[st] = {rel: (_strip(json.loads((out / st / rel).read_text()), dataset)
                          if rel.endswith(".json") else digest)
                    for rel, digest in meta["files"].items()}
    return out_


def assert_gone_within(pids, seconds: float = OUTLIVE_S) -> None:
    left = still_running(pids, seconds)
    assert left == [], f"workers {left} outlived their parent by more than {seconds} s"


def ran(out: Path) -> dict[str, bool]:
    """stage -> whether the last run into ``out`` ran it (False: reused), from run.json."""
    return {s["name"]: s["ran"] for s in json.loads((out / "run.json").read_text())["stages"]}


def leftovers(out: Path) -> list[str]:
    return sorted(p.name for p in out.iterdir() if LEFTOVER.match(p.name))


class Run:
    """``python -m elastocal -q run`` in its own session (a process group like a terminal's
    foreground job), paused by the test hook at ``pause`` if given."""

    def __init__(self, dataset: Path, out: Path, pause: str | None = None, args=()):
        self.out = out
        self.flag = out.parent / f"{out.name}.paused"
        self.flag.unlink(missing_ok=True)
        env = {**os.environ, "PYTHONPATH": str(REPO)}
        if pause:
            env.update(ELASTOCAL_TEST_PAUSE_AT=pause, ELASTOCAL_TEST_PAUSE_FLAG=str(self.flag))
        self.stderr_path = out.parent / f"{out.name}.stderr"
        with self.stderr_path.open("w") as err:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "elastocal", "-q", "run", "--dataset", str(dataset),
                 "--out", str(out), *CLI_OPTIONS, *args],
                stdout=subprocess.DEVNULL, stderr=err, env=env, start_new_session=True,
                preexec_fn=as_terminal_job)

    def wait_paused(self) -> None:
        deadline = time.monotonic() + PAUSE_TIMEOUT_S
        while not self.flag.is_file():
            assert self.proc.poll() is None, f"the run ended ({self.proc.returncode}) before " \
                                             f"its pause: {self.stderr()}"
            assert time.monotonic() < deadline, "no pause"
            time.sleep(0.1)

    def wait_workers(self, n: int = 2) -> list[int]:
        """The pool workers, once ``n`` of them run."""
        deadline = time.monotonic() + PAUSE_TIMEOUT_S
        while len(kids := children(self.proc.pid)) < n:
            assert self.proc.poll() is None, self.stderr()
            assert time.monotonic() < deadline, "no workers"
            time.sleep(0.05)
        return kids

    def signal(self, sig: int) -> None:
        """SIGINT and SIGTERM to the process group (the workers get them too, as from a
        terminal or ``kill -- -pgid``); SIGKILL to the parent alone (orphaning its workers
        but for their death signal)."""
        if sig == signal.SIGKILL:
            os.kill(self.proc.pid, sig)
        else:
            os.killpg(self.proc.pid, sig)

    def wait(self) -> int:
        try:
            return self.proc.wait(timeout=EXIT_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            raise AssertionError(f"the run did not end within {EXIT_TIMEOUT_S} s of the "
                                 "signal") from None

    def stderr(self) -> list[str]:
        return [ln for ln in self.stderr_path.read_text().splitlines() if ln.strip()]


#: what the command says and returns for each signal (SIGKILL: nothing, -9)
EXPECTED = {signal.SIGINT: (130, ["elastocal run: interrupted"]),
            signal.SIGTERM: (143, ["elastocal run: terminated"]),
            signal.SIGKILL: (-signal.SIGKILL, [])}


def interrupt(run: Run, sig: int, workers: list[int]) -> None:
    """Signal ``run``; check its exit, its one line, and that its pool workers (none when
    every stage with parallel work was reused so far) are gone."""
    assert all(alive(w) for w in workers)
    run.signal(sig)
    rc = run.wait()
    err = run.stderr()
    assert not any("Traceback" in ln for ln in err)
    # the command's own lines; a stage that ran before the signal may have warned (the
    # intrinsics stage names outlier board frames: "intrinsics: outlier frame(s) ...")
    assert (rc, [ln for ln in err if ln.startswith("elastocal")]) == EXPECTED[sig]
    assert_gone_within(workers)
    if sig != signal.SIGKILL:  # it cleaned up its temporary folders itself
        assert leftovers(run.out) == []


# --------------------------------------------------------------------------- the kill matrix
def _points(signal_index: int) -> list[str]:
    """Where a chain stops its runs: every stage once, alternately after the stage wrote
    its files but before the commit (``stage:work``) and right after the commit; the three
    signals alternate the other way round, so that every stage meets every signal and both
    points."""
    return [f"{st}:work" if (i + signal_index) % 2 == 0 else st for i, st in enumerate(STAGES)]


def kill_chain(dataset: Path, out: Path, sig: int, signal_index: int) -> dict:
    """Interrupt runs into ``out`` inside the vision stage's pool map, then at every point
    of :func:`_points`, then run to the end; returns the final results."""
    run = Run(dataset, out)
    interrupt(run, sig, run.wait_workers())
    assert not (out / "vision" / "stage.json").exists()
    committed: dict[str, str] = {}  # stage -> its stage.json at the interrupt that saw it
    for point in _points(signal_index):
        stage, _, where = point.partition(":")
        run = Run(dataset, out, pause=point)
        run.wait_paused()
        interrupt(run, sig, children(run.proc.pid))
        for st in STAGES[:STAGES.index(stage) + (0 if where else 1)]:
            committed.setdefault(st, (out / st / "stage.json").read_text())
        if where and sig == signal.SIGKILL:  # its written but uncommitted stage is left
            assert [n for n in leftovers(out) if n.startswith(f".{stage}.tmp-")]
        if where:
            assert not (out / stage / "stage.json").exists()
    run = Run(dataset, out)
    assert run.wait() == 0, run.stderr()
    assert leftovers(out) == []
    # a stage committed before an interrupt was never run again
    assert {st: (out / st / "stage.json").read_text() for st in committed} == committed
    return results(out, dataset)


@pytest.mark.slow
def test_kill_matrix_every_signal_at_every_stage_ends_like_an_uninterrupted_run(
        dataset, reference, tmp_path):
    want = results(reference, dataset)
    sigs = (signal.SIGINT, signal.SIGTERM, signal.SIGKILL)
    # the three chains are independent (own run folders): run them side by side
    with ThreadPoolExecutor(len(sigs)) as ex:
        futs = {sig.name: ex.submit(kill_chain, dataset, tmp_path / sig.name, sig, i)
                for i, sig in enumerate(sigs)}
        got = {name: f.result() for name, f in futs.items()}
    for name, res in got.items():
        assert res == want, (name, differences(res, want)[:10])
    assert (tmp_path / "SIGKILL" / "report.html").is_file()


# --------------------------------------------------------------------------- revert, options
def _edit_robot(ds: Path) -> bytes:
    """Move the nominal a_1 by 1 mm (the identified model changes); returns the old text."""
    p = ds / "robot.toml"
    old = p.read_bytes()
    assert old.count(b"a_mm = 117.16\n") == 1
    p.write_bytes(old.replace(b"a_mm = 117.16\n", b"a_mm = 118.16\n"))
    return old


class _Stop(Exception):
    pass


@pytest.mark.parametrize("sig,point", [(signal.SIGKILL, "identify:work"),
                                       (signal.SIGINT, "identify")],
                         ids=["SIGKILL-before-the-commit", "SIGINT-after-the-commit"])
def test_a_reverted_edit_gives_back_the_original_model(dataset, reference, tmp_path, sig,
                                                       point):
    """Issue 10: interrupt a run after identify replaced a model, revert the edit, run
    again: the model is the one of the original input, not the interrupted run's."""
    ds, out = tmp_path / "ds", tmp_path / "out"
    shutil.copytree(dataset, ds)
    shutil.copytree(reference, out)
    old = _edit_robot(ds)
    run = Run(ds, out, pause=point)
    run.wait_paused()
    # the interrupted run has written another model (committed, or not yet: then in its
    # temporary folder)
    models = [_strip(json.loads(p.read_text()), ds) for d in [out / "identify",
                                                          *out.glob(".identify.tmp-*")]
              if (p := d / "default" / "load_0kg.json").is_file()]
    original = results(reference, dataset)["identify"]["default/load_0kg.json"]
    assert any(m != original for m in models)
    interrupt(run, sig, children(run.proc.pid))
    (ds / "robot.toml").write_bytes(old)
    run = Run(ds, out, pause="validate")
    run.wait_paused()
    interrupt(run, signal.SIGKILL, children(run.proc.pid))
    stages = ("vision", "handeye", "poses", "identify", "validate")
    got, want = results(out, ds, stages), results(reference, dataset, stages)
    assert got == want, differences(got, want)[:10]
    assert leftovers(out) == []


def test_a_second_run_with_other_options_matches_a_fresh_run_with_them(dataset, reference,
                                                                       tmp_path):
    """Two runs into one folder, the second with another order and method set: its outputs
    are those of a fresh run with its options (none of the first run's models survive)."""
    other = ["--compare", "adaptive", "--order", "3", "--no-lab"]
    shared, fresh = tmp_path / "shared", tmp_path / "fresh"
    shutil.copytree(reference, shared)
    for out in (shared, fresh):
        run = Run(dataset, out, args=other)
        assert run.wait() == 0, run.stderr()
    assert ran(shared) == {"intrinsics": False, "vision": False, "handeye": False,
                           "poses": False, "identify": True, "validate": True, "budget": True,
                           "report": True}
    stages = ("intrinsics", "vision", "handeye", "poses", "identify", "validate", "budget")
    got, want = results(shared, dataset, stages), results(fresh, dataset, stages)
    assert got == want, differences(got, want)[:10]
    assert (sorted(p.relative_to(shared / "identify") for p in (shared / "identify").rglob("*"))
            == sorted(p.relative_to(fresh / "identify") for p in (fresh / "identify").rglob("*")))


def _first_stage_run(dataset: Path, out: Path, options: RunOptions) -> str | None:
    """The first stage a run with ``options`` would run (None: it reuses every stage).
    The run is stopped as that stage starts, so nothing is written; later stages read the
    stage that runs, so they all run too."""
    def progress(event):
        if event.status == "started":
            raise _Stop(event.name)

    try:
        run_pipeline(dataset, out, options, progress=progress)
    except _Stop as e:
        return str(e)
    return None


#: every setting of a run, changed, and the first stage it makes run again
FLIPS = [
    ({"method": "adaptive"}, "identify"),
    ({"compare_methods": ("adaptive",)}, "identify"),
    ({"order": 3}, "identify"),
    ({"effects": "marker:dofs=tx+ty"}, "identify"),
    ({"allow_unconverged": True}, "identify"),
    ({"force_handeye": True}, "handeye"),
    ({"lab": False}, "report"),
    ({"lab_max_steps": 1}, "lab"),
    ({"from_stage": "poses"}, "poses"),
    ({"scheduler": "serial"}, None),
    ({"workers": 1}, None),
    ({"quiet": False}, None),
]


def test_every_option_reruns_the_stages_that_use_it_and_no_other(dataset, reference,
                                                                  tmp_path):
    from dataclasses import fields, replace

    covered = {k for change, _ in FLIPS for k in change}
    assert covered == {f.name for f in fields(RunOptions)}  # a new option needs a row
    out = tmp_path / "out"
    shutil.copytree(reference, out)
    got = {next(iter(change)): _first_stage_run(dataset, out, replace(OPTIONS, **change))
           for change, _ in FLIPS}
    assert got == {next(iter(change)): first for change, first in FLIPS}
    # a committed file changed behind the run's back: its stage runs again
    model = out / "identify" / "default" / "load_0kg.json"
    model.write_text(model.read_text() + " ")  # the same JSON, another file
    assert _first_stage_run(dataset, out, OPTIONS) == "identify"


def test_touched_or_copied_images_rerun_nothing(dataset, reference, tmp_path):
    """Content, not mtimes: a copied dataset (new paths, inodes, times) re-runs only the
    report (which names the dataset folder); touching every image costs one re-read of
    each and no stage; a run after that reads nothing."""
    ds, out = tmp_path / "ds", tmp_path / "out"
    shutil.copytree(dataset, ds)
    shutil.copytree(reference, out)
    time.sleep(2.1)  # older than pipeline.cache.RACY_S: the digests read next are remembered
    res = run_pipeline(ds, out, OPTIONS)
    assert [r.name for r in res.stages if r.ran] == ["report"]
    images = sorted((ds / "images").rglob("*.png"))
    for p in images:
        os.utime(p)
    time.sleep(2.1)
    res = run_pipeline(ds, out, OPTIONS)
    assert not any(r.ran for r in res.stages)
    assert res.input_digests["files_read"] == len(images)
    res = run_pipeline(ds, out, OPTIONS)
    assert not any(r.ran for r in res.stages)
    assert res.input_digests["files_read"] == 0


# --------------------------------------------------------------------------- the lock
def test_a_second_run_on_the_same_folder_is_refused_with_the_pid(dataset, reference,
                                                                 tmp_path, capsys):
    out = tmp_path / "out"
    shutil.copytree(reference, out)
    run = Run(dataset, out, pause="vision")  # holds the lock while it pauses
    run.wait_paused()
    with pytest.raises(InputError, match=f"another elastocal run is using this output "
                                         rf"folder \(pid {run.proc.pid} on "):
        run_pipeline(dataset, out, OPTIONS)
    assert main(["run", "--dataset", str(dataset), "--out", str(out), *CLI_OPTIONS]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"pid {run.proc.pid}" in err[0]
    interrupt(run, signal.SIGKILL, children(run.proc.pid))
    # the lock file of the killed run is still there, naming it; it is taken over silently
    assert f'"pid": {run.proc.pid}' in (out / LOCK_NAME).read_text()
    res = run_pipeline(dataset, out, OPTIONS)
    assert not any(r.ran for r in res.stages)


def test_lock_and_leftover_names(tmp_path):
    with RunLock(tmp_path):
        with pytest.raises(InputError, match=f"pid {os.getpid()} on"):
            RunLock(tmp_path).acquire()
    with RunLock(tmp_path):  # released: free again
        pass
    from pipeline.rundir import remove_leftovers

    theirs = [".vision.tmp-123-ab12cd34", ".lab.old-9-00ff", ".lab.0123456789ab", ".lab.old",
              ".run.json.0123456789ab.tmp", "..elastocal-digests.json.0123456789ab.tmp"]
    users = ["vision.tmp-1-ab", ".vision-notes", ".mylab.0123456789ab", ".lab.tmp-x-1",
             "notes.txt", ".run.json.backup"]
    for name in theirs + users:
        (tmp_path / name).mkdir()
    assert sorted(remove_leftovers(tmp_path)) == sorted(theirs)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(users + [LOCK_NAME])


# --------------------------------------------------------------------------- synth
def test_ctrl_c_on_synth_prints_one_line_and_leaves_no_worker_or_temporary(tmp_path):
    out = tmp_path / "ds"
    err_path = tmp_path / "stderr"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    with err_path.open("w") as err:
        p = subprocess.Popen(
            [sys.executable, "-m", "elastocal", "-q", "synth", "--out", str(out), "--configs",
             "30", "--frames", "2", "--scale", "0.25", "--validation", "0", "--workers", "2"],
            stdout=subprocess.DEVNULL, stderr=err, env=env, start_new_session=True,
            preexec_fn=as_terminal_job)
    try:
        deadline = time.monotonic() + PAUSE_TIMEOUT_S
        # the spawned renderers (the resource tracker is a child too): signal them while
        # they are still starting up, the moment the old pool printed import tracebacks
        while len(workers := [c for c in children(p.pid) if b"spawn_main" in cmdline(c)]) < 2:
            assert p.poll() is None and time.monotonic() < deadline
            time.sleep(0.02)
        os.killpg(p.pid, signal.SIGINT)
        assert p.wait(timeout=EXIT_TIMEOUT_S) == 130
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert [ln for ln in err_path.read_text().splitlines() if ln.strip()] == [
        "elastocal synth: interrupted"]
    assert_gone_within(workers)
    assert sorted(q.name for q in tmp_path.iterdir()) == ["stderr"]  # no .ds.<hex> folder
