"""Bad input and faults across the CLI: one ``error:`` line naming the file or option, exit code 2,
nothing half-written (issue 16's list). Every case stops before any training or simulation."""

from __future__ import annotations

import errno
import json
import logging
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import make_toy_dataset
from typer.testing import CliRunner

from wastegan import atomic
from wastegan.locking import FolderInUse, folder_lock
from wastegan_cli.common import disk_full, user_errors
from wastegan_cli.main import app

torch.set_num_threads(1)
cli = CliRunner()


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A toy dataset, a file that is not a folder, random bytes and a GAN checkpoint (wrong kind)."""
    from wastegan.gan.config import load_preset
    from wastegan.gan.train import GanTrainer

    base = tmp_path_factory.mktemp("faults")
    data = make_toy_dataset(base / "toy", splits=(("train", 3), ("val", 1), ("test", 1)))
    (base / "afile").write_text("not a folder")
    (base / "random.pt").write_bytes(np.random.default_rng(0).bytes(4096))
    GanTrainer(load_preset("tiny"), data, base / "gan", seed=0, progress=False).train(1)
    listed = make_toy_dataset(base / "listed", splits=(("train", 2),))
    (listed / "meta.json").write_text("[1, 2, 3]")
    broken = make_toy_dataset(base / "broken", splits=(("train", 2),))
    (broken / "meta.json").write_text('{"classes": ')
    one = make_toy_dataset(base / "one", splits=(("train", 1),))
    badcam = make_toy_dataset(base / "badcam", splits=(("train", 2),))
    (badcam / "meta.json").write_text('{"camera": {"width": "wide", "height": 48, "fx": 50.0, "fy": 50.0, '
                                      '"cx": 31.5, "cy": 23.5}}')
    return {"base": base, "data": data, "afile": base / "afile", "random": base / "random.pt",
            "gan": base / "gan" / "checkpoint.pt", "listed": listed, "broken": broken, "one": one, "badcam": badcam}


def run(args: list[str]):
    return cli.invoke(app, [str(a) for a in args])


def assert_user_error(result, *names: str) -> None:
    assert result.exit_code == 2, result.output
    lines = [line for line in result.output.splitlines() if line.startswith("error: ")]
    assert len(lines) == 1, result.output
    assert "Traceback" not in result.output
    for name in names:
        assert name in lines[0], (name, lines[0])


# (command, the words the error line must hold); {x} are filled from ``files`` and tmp_path.
CASES = {
    "data render --out FILE": (["data", "render", "--n", "1", "--out", "{afile}"], ["--out", "afile"]),
    "gan train --out FILE": (["gan", "train", "--data", "{data}", "--steps", "1", "--out", "{afile}"], ["--out"]),
    "gan generate --out FILE": (["gan", "generate", "--checkpoint", "{gan}", "--n", "1", "--out", "{afile}"],
                                ["--out", "afile"]),
    "seg eval --out FILE": (["seg", "eval", "--checkpoint", "{random}", "--data", "{data}", "--out", "{afile}"],
                            ["--out", "afile"]),
    "grasp predict --out in FILE": (["grasp", "predict", "--checkpoint", "oracle", "--image", "{image}", "--labels",
                                     "{mask}", "--out", "{afile}/overlay.png"], ["--out", "afile", "is a file"]),
    "grasp predict --out DIR": (["grasp", "predict", "--checkpoint", "oracle", "--image", "{image}", "--labels",
                                 "{mask}", "--out", "{data}"], ["--out", "is a folder"]),
    "sim trial --out FILE": (["sim", "trial", "--out", "{afile}"], ["--out", "afile"]),
    "sim trial --html in FILE": (["sim", "trial", "--out", "{tmp}/t", "--html", "{afile}/r.html"], ["--html"]),
    "sim trials --out FILE": (["sim", "trials", "--segmenter", "oracle", "--out", "{afile}"], ["--out"]),
    "sim tune --out FILE": (["sim", "tune", "--segmenter", "oracle", "--trials", "1", "--out", "{afile}"], ["--out"]),
    "seg train --out FILE": (["seg", "train", "--real", "{data}", "--preset", "tiny", "--out", "{afile}"], ["--out"]),
    "data check meta.json list": (["data", "check", "{listed}"], ["meta.json", "JSON object"]),
    "data check meta.json broken": (["data", "check", "{broken}"], ["meta.json", "not valid JSON"]),
    "data check meta.json camera type": (["data", "check", "{badcam}"], ["meta.json", "camera: width", "'wide'"]),
    "seg train meta.json list": (["seg", "train", "--real", "{listed}", "--preset", "tiny", "--out", "{tmp}/r"],
                                 ["meta.json", "JSON object"]),
    "gan train meta.json list": (["gan", "train", "--data", "{listed}", "--preset", "tiny", "--steps", "1",
                                  "--out", "{tmp}/g"], ["meta.json"]),
    "grasp predict camera meta.json list": (["grasp", "predict", "--checkpoint", "oracle", "--image", "{image}",
                                             "--labels", "{mask}", "--camera", "{listed}", "--out", "{tmp}/o.png"],
                                            ["meta.json"]),
    "seg train --threads -1": (["seg", "train", "--real", "{data}", "--preset", "tiny", "--threads", "-1",
                                "--out", "{tmp}/r"], ["--threads"]),
    "seg train --threads 0": (["seg", "train", "--real", "{data}", "--preset", "tiny", "--threads", "0",
                               "--out", "{tmp}/r"], ["--threads"]),
    "seg sweep --threads -1": (["seg", "sweep", "--real", "{data}", "--threads", "-1", "--out", "{tmp}/s"],
                               ["--threads"]),
    "seg train --ratio -1": (["seg", "train", "--real", "{data}", "--preset", "tiny", "--ratio", "-1",
                              "--out", "{tmp}/r"], ["--ratio", "-1"]),
    "seg train one image": (["seg", "train", "--real", "{one}", "--preset", "tiny", "--out", "{tmp}/r"],
                            ["train", "at least 2"]),
    "sim trial --seed -1": (["sim", "trial", "--seed", "-1", "--out", "{tmp}/t"], ["--seed", "-1"]),
    "sim trial random bytes": (["sim", "trial", "--segmenter", "{random}", "--out", "{tmp}/t"], ["random.pt"]),
    "sim trials random bytes": (["sim", "trials", "--segmenter", "a={random}", "--runs", "1", "--paper-only-runs",
                                 "0", "--out", "{tmp}/b"], ["'a'", "random.pt", "not a readable checkpoint"]),
    "sim trials GAN checkpoint": (["sim", "trials", "--segmenter", "a={gan}", "--runs", "1", "--paper-only-runs",
                                   "0", "--out", "{tmp}/b"], ["'a'", "checkpoint.pt", "not a wastegan segmenter"]),
    "sim tune random bytes": (["sim", "tune", "--segmenter", "{random}", "--trials", "2", "--out", "{tmp}/b"],
                              ["random.pt", "not a readable checkpoint"]),
    "sim tune GAN checkpoint": (["sim", "tune", "--segmenter", "{gan}", "--trials", "2", "--out", "{tmp}/b"],
                                ["checkpoint.pt", "not a wastegan segmenter"]),
    "sim tune held-out seed = tuning seed": (["sim", "tune", "--segmenter", "oracle", "--trials", "1",
                                              "--holdout-seed", "0", "--out", "{tmp}/b"], ["held-out", "seed"]),
    # sizes: refused before the first item, not after a list over range(n)
    "data render --n 10**12": (["data", "render", "--n", str(10**12), "--out", "{tmp}/d"], ["--n", "six digits"]),
    "data render more than the disk": (["data", "render", "--n", "999999", "--width", "4096", "--height", "4096",
                                        "--out", "{tmp}/d"], ["--n 999999", "GB free"]),
    "gan generate --n 10**12": (["gan", "generate", "--checkpoint", "{gan}", "--n", str(10**12), "--out", "{tmp}/g"],
                                ["--n", "six digits"]),
    "sim trials no run": (["sim", "trials", "--segmenter", "oracle", "--runs", "0", "--paper-only-runs", "0",
                           "--out", "{tmp}/b"], ["--runs", "no trial"]),
    "sim tune bad storage URL": (["sim", "tune", "--segmenter", "oracle", "--trials", "1", "--runs-per-trial", "1",
                                  "--paper-only-runs", "1", "--storage", "bogus://x", "--out", "{tmp}/b"],
                                 ["bogus://x", "Optuna storage"]),
    "sim tune truncated study.db": (["sim", "tune", "--segmenter", "oracle", "--trials", "1", "--runs-per-trial", "1",
                                     "--paper-only-runs", "1", "--storage", "sqlite:///{afile}", "--out", "{tmp}/b"],
                                    ["afile", "Optuna storage", "file is not a database"]),
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_input_is_one_error_line_exit_2_and_nothing_written(case, files, tmp_path):
    args, words = CASES[case]
    names = {k: str(v) for k, v in files.items() if isinstance(v, Path)}
    names.update(tmp=str(tmp_path), image=str(files["data"] / "test/data/test_0000.png"),
                 mask=str(files["data"] / "test/sem_seg/test_0000.png"))
    before = files["afile"].read_text()
    result = run([a.format(**names) for a in args])
    assert_user_error(result, *words)
    assert list(tmp_path.iterdir()) == []  # no run folder, study, batch or overlay was started
    assert files["afile"].read_text() == before
    assert not (files["data"] / "overlay.png").exists()


def test_a_seg_train_that_failed_on_bad_data_leaves_no_run_to_resume(files, tmp_path):
    bad = make_toy_dataset(tmp_path / "bad", splits=(("train", 2), ("val", 1)))
    mask = bad / "val" / "sem_seg" / "val_0000.png"
    good = mask.read_bytes()
    mask.write_bytes(b"not a png")  # found only when validation reads it, after the run folder started
    out = tmp_path / "run"
    args = ["seg", "train", "--real", bad, "--preset", "tiny", "--epochs", "1", "--out", out]
    assert_user_error(run(args), "val_0000.png")
    assert not out.exists()
    mask.write_bytes(good)
    again = run(args)  # no --resume needed: the failed attempt never became a run
    assert again.exit_code == 0, again.output
    assert (out / "best.pt").is_file()


# ---------------------------------------------------------------------------------------- locks


LOCK_HOLDER = """
import sys, time
from wastegan.locking import folder_lock
with folder_lock(sys.argv[1]):
    print("locked", flush=True)
    time.sleep(60)
"""


@pytest.fixture
def locked(tmp_path):
    """A folder another process holds the lock on (a second writer's view)."""
    folder = tmp_path / "busy"
    proc = subprocess.Popen([sys.executable, "-c", LOCK_HOLDER, str(folder)], stdout=subprocess.PIPE, text=True,
                            env={"PYTHONPATH": str(Path(__file__).parents[1]), "PATH": "/usr/bin:/bin"})
    try:
        assert proc.stdout.readline().strip() == "locked"
        yield folder, proc.pid
    finally:
        proc.kill()
        proc.wait()


@pytest.mark.parametrize("command", [
    ["sim", "trials", "--segmenter", "oracle", "--runs", "1", "--paper-only-runs", "0"],
    ["sim", "tune", "--segmenter", "oracle", "--trials", "1", "--runs-per-trial", "1", "--paper-only-runs", "1"],
])
def test_a_second_writer_of_a_batch_or_study_folder_is_refused(command, locked):
    folder, pid = locked
    start = time.monotonic()
    result = run([*command, "--out", folder])
    assert_user_error(result, "--out", str(folder), "in use by another process", f"pid {pid}")
    assert time.monotonic() - start < 60  # refused at once, not after waiting
    assert sorted(p.name for p in folder.iterdir()) == [".lock"]


@pytest.mark.parametrize("command", [
    ["seg", "train", "--real", "DATA", "--preset", "tiny", "--epochs", "1"],
    ["gan", "train", "--data", "DATA", "--preset", "tiny", "--steps", "1"],
    ["gan", "train", "--data", "DATA", "--steps", "2", "--resume"],
    ["gan", "generate", "--checkpoint", "GAN", "--n", "1"],
])
def test_a_second_writer_of_a_training_run_is_refused(command, locked, files):
    folder, pid = locked
    stand_in = {"DATA": str(files["data"]), "GAN": str(files["gan"])}
    result = run([*(stand_in.get(a, a) for a in command), "--out", folder])
    assert_user_error(result, "--out", str(folder), "in use by another process", f"pid {pid}")
    assert sorted(p.name for p in folder.iterdir()) == [".lock"]


def test_the_lock_goes_with_its_holder_and_an_unused_new_folder_is_removed(tmp_path):
    folder = tmp_path / "new"
    with folder_lock(folder):
        with pytest.raises(FolderInUse, match="in use"):  # a second open file is a second writer
            with folder_lock(folder):
                pass
    assert not folder.exists()  # created for a job that wrote nothing: gone again
    with folder_lock(folder):
        (folder / "x").write_text("1")
    with folder_lock(folder):  # released: the next writer gets it
        pass
    assert sorted(p.name for p in folder.iterdir()) == [".lock", "x"]


# ------------------------------------------------------------------------------------ full disk


@pytest.fixture
def full_disk(monkeypatch):
    """Atomic writes go to /dev/full: every write fails with ENOSPC as on a full disk."""
    real_open = open

    def to_dev_full(path, mode="r", *args, **kwargs):
        if "w" in mode or "a" in mode:
            return real_open("/dev/full", mode, *args, **kwargs)
        return real_open(path, mode, *args, **kwargs)

    monkeypatch.setattr(atomic, "open", to_dev_full, raising=False)


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_a_full_disk_is_an_error_line_and_leaves_no_partial_file(files, tmp_path, full_disk):
    out = tmp_path / "overlay.png"
    result = run(["grasp", "predict", "--checkpoint", "oracle", "--image", files["data"] / "test/data/test_0000.png",
                  "--labels", files["data"] / "test/sem_seg/test_0000.png", "--out", out])
    assert_user_error(result, "no space left", str(out))
    stats = run(["data", "stats", files["data"], "--json", tmp_path / "freq.json"])
    assert_user_error(stats, "no space left", "freq.json")
    with pytest.raises(OSError) as info:
        atomic.torch_save(tmp_path / "ckpt.pt", {"w": torch.zeros(1000)})
    assert info.value.errno == errno.ENOSPC and info.value.filename == str(tmp_path / "ckpt.pt")
    assert list(tmp_path.iterdir()) == []  # neither targets nor temporary files


def _file_size_limit(limit: int):
    def apply():
        import resource

        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return apply


@pytest.mark.parametrize("command", ["seg_train", "data_stats_plot", "grasp_predict", "data_render"])
def test_the_file_size_limit_is_an_error_line_and_leaves_no_partial_file(files, tmp_path, command):
    """Under ``ulimit -f`` every write past the limit fails with EFBIG (Python ignores SIGXFSZ): a
    checkpoint through torch, a figure through matplotlib, an overlay PNG through OpenCV, a rendered
    frame's records."""
    out = tmp_path / "out"
    args = {"seg_train": ["seg", "train", "--real", files["data"], "--preset", "tiny", "--epochs", "1", "--out", out],
            "data_stats_plot": ["data", "stats", files["data"], "--plot", out / "stats.png"],
            "grasp_predict": ["grasp", "predict", "--checkpoint", "oracle", "--image",
                              files["data"] / "test/data/test_0000.png", "--labels",
                              files["data"] / "test/sem_seg/test_0000.png", "--out", out / "overlay.png"],
            "data_render": ["data", "render", "--domain", "plant", "--split", "train", "--n", "1", "--width", "64",
                            "--height", "48", "--out", out]}[command]
    limit = {"seg_train": 4096, "data_stats_plot": 2048, "grasp_predict": 256, "data_render": 1024}[command]
    result = subprocess.run([sys.executable, "-m", "wastegan_cli", *map(str, args)], capture_output=True, text=True,
                            preexec_fn=_file_size_limit(limit), timeout=600)
    errors = [line for line in result.stderr.splitlines() if line.startswith("error: ")]
    assert result.returncode == 2 and len(errors) == 1 and "Traceback" not in result.stderr, result.stderr
    assert "File too large" in errors[0] and "ulimit -f" in errors[0]
    assert not [p for p in out.rglob("*") if p.is_file() and atomic.is_temp_name(p.name)]


def test_disk_full_is_recognised_through_wrappers():
    import sqlite3

    try:
        try:
            raise OSError(errno.ENOSPC, "No space left on device")
        except OSError as err:
            raise RuntimeError("writer failed") from err
    except RuntimeError as wrapped:
        assert disk_full(wrapped)
    assert disk_full(sqlite3.OperationalError("database or disk is full"))
    assert not disk_full(ValueError("bad value"))

    @user_errors
    def command():
        raise OSError(errno.ENOSPC, "No space left on device", "/data/x.png")

    import typer

    with pytest.raises(typer.Exit) as info:
        command()
    assert info.value.exit_code == 2


# -------------------------------------------------------------------- temporary files and logs


def test_temporary_files_do_not_look_like_data_and_a_later_run_removes_them(files, tmp_path, monkeypatch):
    from wastegan.data.layout import list_frames

    names = []
    real_replace = atomic.os.replace
    monkeypatch.setattr(atomic.os, "replace", lambda a, b: (names.append(Path(a).name), real_replace(a, b)))
    atomic.write_png(tmp_path / "frame.png", np.zeros((4, 4, 3), np.uint8))
    monkeypatch.undo()
    assert names and not names[0].endswith(".png") and atomic.is_temp_name(names[0])

    out = tmp_path / "gen"
    args = ["gan", "generate", "--checkpoint", files["gan"], "--n", "2", "--out", out]
    assert run(args).exit_code == 0
    data = out / "train" / "data"
    stale = [data / ".gan_000009.png.k9x_2abc.tmp", data / ".gan_000010.png.q1w2e3r4.tmp.png"]  # a kill -9's leftovers
    for path in stale:
        path.write_bytes(b"half")
    assert len(list_frames(out, "train")) == 2  # readers skip them
    assert run(args).exit_code == 0
    assert not any(p.exists() for p in stale)
    assert sorted(p.name for p in data.iterdir()) == ["gan_000000.png", "gan_000001.png"]


def test_drakes_half_space_notice_is_silenced_and_other_drake_warnings_are_not(caplog):
    import drake_systems.scene  # noqa: F401 - installs the filter

    drake_log = logging.getLogger("drake")
    with caplog.at_level(logging.WARNING, logger="drake"):
        drake_log.warning("Rigid (non-deformable) half spaces are not currently supported for deformable contact; "
                          "registration is allowed, but no contact data will be reported.")
        drake_log.warning("something else")
    assert [r.getMessage() for r in caplog.records] == ["something else"]


def test_data_check_accepts_a_valid_or_absent_meta_json(files, tmp_path):
    ok = run(["data", "check", files["data"]])  # no meta.json, like the real ZeroWaste-f
    assert ok.exit_code == 0 and "OK" in ok.output
    with_meta = make_toy_dataset(tmp_path / "m", splits=(("train", 1),))
    (with_meta / "meta.json").write_text(json.dumps({"domain": "plant"}))
    assert run(["data", "check", with_meta]).exit_code == 0


def _terminal_sigint() -> None:
    """The child takes SIGINT as a terminal's Ctrl-C would reach it: a test runner started in the background
    (``nohup``, ``&`` in a non-interactive shell) passes SIGINT on as ignored, and Python then keeps it
    ignored."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize("command", ["seg_train", "gan_train"])
def test_ctrl_c_is_one_line_exit_130_and_the_run_resumes(files, tmp_path, command):
    """SIGINT once the first state is on disk: exit 130, one line saying what is kept and how to go on, no
    traceback, and the state is still there (resuming from it is tested with each trainer)."""
    import signal

    out = tmp_path / "run"
    args = {"seg_train": ["seg", "train", "--real", files["data"], "--preset", "tiny", "--epochs", "500", "--out", out],
            "gan_train": ["gan", "train", "--data", files["data"], "--preset", "tiny", "--steps", "100000",
                          "--out", out]}[command]
    state = out / ("last.pt" if command == "seg_train" else "checkpoint.pt")
    process = subprocess.Popen([sys.executable, "-m", "wastegan_cli", *map(str, args)], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, preexec_fn=_terminal_sigint)
    deadline = time.monotonic() + 300
    while not state.is_file() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr
    kept = {"seg_train": f"interrupted: wastegan seg train: {out}/last.pt, written after each epoch, is kept; "
                         "the same command with --resume continues from it",
            "gan_train": f"interrupted: wastegan gan train: {out}/checkpoint.pt, written every checkpoint_every "
                         "steps, is kept; the same command with --resume continues from it bit for bit"}[command]
    assert "Traceback" not in stderr and stderr.count("interrupted:") == 1 and kept in stderr, stderr
    assert state.is_file()


def test_ctrl_c_of_a_trial_batch_with_workers_is_one_line_and_no_worker_traceback(tmp_path):
    """The terminal's SIGINT reaches the batch and its workers alike: the workers ignore it, the batch keeps
    the finished rows and ends them; exit 130 with one line, no traceback from any process."""
    import signal

    from conftest import sparse_lab_cell

    cell = tmp_path / "cell.yaml"
    sparse_lab_cell().save(cell)
    out = tmp_path / "batch"
    process = subprocess.Popen([sys.executable, "-m", "wastegan_cli", "sim", "trials", "--segmenter", "oracle",
                                "--runs", "8", "--paper-only-runs", "0", "--workers", "2", "--cell-config", str(cell),
                                "--no-thumbnails", "--out", str(out)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                               preexec_fn=_terminal_sigint)
    rows = out / "results.jsonl"
    deadline = time.monotonic() + 300
    while not (rows.is_file() and rows.read_text().strip()) and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    os.killpg(process.pid, signal.SIGINT)  # the whole process group, as Ctrl-C in a terminal
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr
    assert "Traceback" not in stderr and stderr.count("interrupted:") == 1, stderr
    assert f"interrupted: wastegan sim trials: the finished trials are in {out}/results.jsonl" in stderr, stderr
    assert len(rows.read_text().splitlines()) >= 1  # the finished rows are kept for the resume


@pytest.mark.parametrize("argv, kept", [
    (["sim", "tune", "--segmenter", "oracle", "--out", "st"], "completed Optuna trials are in st/study.db"),
    (["data", "render", "--domain", "lab", "--out", "d"], "the complete frames are kept"),
    (["seg", "sweep", "--out", "sw"], "the finished cells are kept"),
    (["gan", "generate", "--out", "g"], "the pairs written are kept"),
    (["data", "stats", "d"], "finished outputs are kept; run the same command again"),
])
def test_every_long_command_says_what_an_interrupt_kept(argv, kept):
    from wastegan_cli.main import interrupted_line

    line = interrupted_line(argv)
    assert line.startswith("interrupted: ") and kept in line and "\n" not in line
