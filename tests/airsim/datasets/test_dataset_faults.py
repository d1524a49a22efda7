"""Nothing lost: overwrite safety, damaged units repaired by a rerun, workers that die with their parent,
interrupts that say how to resume, and reruns that write nothing. Kills, signals and limits go to the real
console script; the rest runs its ``main`` in this process."""

from __future__ import annotations

import hashlib
import json
import os
import resource
import shutil
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from airsim.datasets import Dataset
from airsim.datasets.integrity import check
from airsim.datasets.store import chunk_file
from tests.airsim.datasets.processes import (
    ROOT,
    WORKBENCH,
    alive,
    interruptible,
    start,
    stop_group,
    wait_for_units,
    workers_of,
)  # fmt: skip
from tests.cli_run import cli_here

SMALL = ["render", "--runway", "KMWH", "--conditions", "morning-clear,night-clear", "--n", "24",
         "--resolution", "48x27", "--unit-size", "8", "--seed", "2", "--workers", "0"]  # fmt: skip
LONG = ["render", "--runway", "KMWH", "--conditions", "morning-clear", "--n", "3000",
        "--resolution", "120x68", "--unit-size", "8", "--workers", "2"]  # fmt: skip


def run(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    """`workbench ARGS` in this process (``tests.cli_run``); what is about the process itself uses ``start``."""
    return cli_here(*args, cwd=cwd)


def snapshot(folder: Path) -> dict[str, tuple[str, int]]:
    """Every file below ``folder`` -> (content hash, mtime): what must not change."""
    return {
        str(p.relative_to(folder)): (hashlib.sha256(p.read_bytes()).hexdigest(), p.stat().st_mtime_ns)
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def images(path: Path) -> np.ndarray:
    return np.asarray(Dataset(path).images[:])


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("small") / "ds"
    res = run(*SMALL, "--out", str(out))
    assert res.returncode == 0, res.stderr
    return out


def test_overwrite_never_deletes_a_folder_that_holds_no_dataset(tmp_path: Path) -> None:
    proj = tmp_path / "proj"
    (proj / "src").mkdir(parents=True)
    (proj / "src" / "main.py").write_text("print('mine')\n")
    (proj / "notes.txt").write_text("mine")
    before = snapshot(proj)
    res = run(*SMALL, "--out", str(proj), "--overwrite")
    assert res.returncode == 2 and "holds no image-dataset" in res.stderr and "--overwrite" not in res.stderr
    assert snapshot(proj) == before


def test_overwrite_refuses_the_working_directory_and_its_parents(tmp_path: Path) -> None:
    (tmp_path / "keep.txt").write_text("mine")
    (tmp_path / "sub").mkdir()
    before = snapshot(tmp_path)
    for out in (".", ".."):
        res = run(*SMALL, "--out", out, "--overwrite", cwd=tmp_path / "sub" if out == ".." else tmp_path)
        assert res.returncode == 2 and "working directory" in res.stderr, res.stderr
    assert snapshot(tmp_path) == before


def test_overwrite_keeps_files_a_user_put_beside_a_dataset(small: Path, tmp_path: Path) -> None:
    ds = tmp_path / "ds"
    shutil.copytree(small, ds)
    (ds / "README.txt").write_text("my notes on this dataset")
    res = run(*[a if a != "2" else "7" for a in SMALL], "--out", str(ds), "--overwrite")  # another seed
    assert res.returncode == 0, res.stderr
    assert (ds / "README.txt").read_text() == "my notes on this dataset"
    assert check(ds) == [] and json.loads((ds / "manifest.json").read_text())["config"]["seed"] == 7


@pytest.mark.parametrize(
    "executor",
    [["--executor", "bogus"], ["--executor", "ray", "--address", "127.0.0.1:9"]],
    ids=["bogus", "ray"],
)
def test_overwrite_keeps_the_old_dataset_when_the_executor_cannot_start(
    small: Path, tmp_path: Path, executor: list[str]
) -> None:
    if "ray" in executor:
        pytest.importorskip("ray", reason="the ray extra is installed by `make venv`")
    ds = tmp_path / "ds"
    shutil.copytree(small, ds)
    before = snapshot(ds)
    other = [a if a != "2" else "7" for a in SMALL]  # another seed: --overwrite would replace it
    res = run(*other, "--out", str(ds), "--overwrite", *executor)
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert snapshot(ds) == before and check(ds) == []


def test_rollout_refuses_an_output_folder_holding_a_dataset(small: Path, tmp_path: Path) -> None:
    ds = tmp_path / "ds"
    shutil.copytree(small, ds)
    before = snapshot(ds)
    res = run("rollout", "--controller", "true", "--n", "2", "--horizon", "1", "--out", str(ds))
    assert res.returncode == 2 and "image-dataset" in res.stderr, res.stderr
    assert snapshot(ds) == before
    assert run("dataset", "info", str(ds)).returncode == 0


def test_a_rerun_renders_a_truncated_unit_again_pixel_for_pixel(small: Path, tmp_path: Path) -> None:
    ds = tmp_path / "ds"
    shutil.copytree(small, ds)
    chunk = chunk_file(ds, 2)
    chunk.write_bytes(chunk.read_bytes()[: chunk.stat().st_size // 2])
    assert any("unit 2" in p for p in check(ds))
    res = run(*SMALL, "--out", str(ds))
    assert res.returncode == 0 and "rendered 8 of 48" in res.stdout, res.stdout + res.stderr
    assert check(ds) == [] and np.array_equal(images(ds), images(small))


def test_check_repair_marks_a_corrupted_unit_so_the_rerun_renders_exactly_it(
    small: Path, tmp_path: Path
) -> None:
    ds = tmp_path / "ds"
    shutil.copytree(small, ds)
    chunk = chunk_file(ds, 4)
    raw = bytearray(chunk.read_bytes())
    raw[len(raw) // 2] ^= 0xFF  # same size: only the hash can tell
    chunk.write_bytes(bytes(raw))
    assert "nothing to do" in run(*SMALL, "--out", str(ds)).stdout  # the cheap rerun check cannot see it
    res = run("dataset", "check", str(ds), "--repair")
    assert res.returncode == 1 and "un-marked 1 unit(s) (4)" in res.stdout, res.stdout
    res = run(*SMALL, "--out", str(ds))
    assert res.returncode == 0 and "rendered 8 of 48" in res.stdout, res.stdout + res.stderr
    assert check(ds) == [] and np.array_equal(images(ds), images(small))


def test_reading_a_damaged_dataset_names_the_unit_and_the_fix(small: Path, tmp_path: Path) -> None:
    ds = tmp_path / "ds"
    shutil.copytree(small, ds)
    chunk_file(ds, 3).write_bytes(b"\x00" * 40)
    from airsim.infra.errors import InputError

    with pytest.raises(InputError, match=r"unit 3 \(rows 24-32\).*dataset check .* --repair"):
        Dataset(ds)[np.arange(48)]


def test_a_rerun_of_a_complete_dataset_writes_nothing(small: Path, tmp_path: Path) -> None:
    ds = tmp_path / "ds"
    shutil.copytree(small, ds)
    before = snapshot(ds)
    res = run(*SMALL, "--out", str(ds))
    assert res.returncode == 0 and "nothing to do" in res.stdout
    assert snapshot(ds) == before


def test_workers_exit_when_their_parent_is_killed(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    proc = start(*LONG, "--out", str(out))
    wait_for_units(out, proc, 3)
    workers = workers_of(proc.pid)
    assert workers, "the render runs no worker processes"
    os.kill(proc.pid, signal.SIGKILL)  # the driver only, as `kill -9 PID` does
    proc.wait()
    deadline = time.time() + 10
    while alive(workers) and time.time() < deadline:
        time.sleep(0.1)
    assert alive(workers) == [], "orphaned workers kept rendering"
    assert run(*LONG, "--out", str(out)).returncode == 0 and check(out) == []


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)], ids=["TERM", "INT"])
def test_an_interrupt_says_how_to_resume_and_the_rerun_completes(tmp_path: Path, sig: int, code: int) -> None:
    out = tmp_path / "ds"
    proc = start(*LONG, "--out", str(out))
    wait_for_units(out, proc, 3)
    workers = workers_of(proc.pid)
    if sig == signal.SIGINT:
        os.killpg(proc.pid, sig)  # Ctrl-C reaches the whole process group
    else:
        os.kill(proc.pid, sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code and "interrupted; run the same command again to resume." in err, err
    assert err.strip().splitlines()[-1] == "interrupted; run the same command again to resume.", (
        err
    )  # no leak warning
    time.sleep(1.0)
    assert alive(workers) == []
    assert check(out)  # stopped mid-run
    res = run(*LONG, "--out", str(out))
    assert res.returncode == 0 and "resumed after" in res.stdout, res.stdout + res.stderr
    assert check(out) == []


def test_a_store_killed_while_it_was_created_is_created_again(small: Path, tmp_path: Path) -> None:
    ds = tmp_path / "ds"
    shutil.copytree(small, ds)
    (ds / "manifest.json").unlink()  # killed before the manifest: no dataset yet, only zarr's own files
    (ds / "zarr.6ebe7ebcdff64bf585b494469ddcffbf.partial").write_bytes(b"{")
    res = run(*SMALL, "--out", str(ds))
    assert res.returncode == 0 and "rendered 48 of 48" in res.stdout, res.stdout + res.stderr
    assert check(ds) == [] and np.array_equal(images(ds), images(small))
    assert not list(ds.glob("*.partial"))


def hashes(folder: Path, skip: tuple[str, ...] = ("run.json",)) -> dict[str, str]:
    """Every file below ``folder`` but ``skip`` -> its content hash: what a repair must give back."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name not in skip
    }


def one_line(res: subprocess.CompletedProcess[str] | tuple[int, str], needle: str) -> None:
    """A refusal: exit 2 and one line on stderr holding ``needle``, no traceback."""
    code, err = res if isinstance(res, tuple) else (res.returncode, res.stderr)
    assert code == 2 and len(err.strip().splitlines()) == 1 and needle in err, err


def test_a_second_writer_is_refused_in_one_line_while_the_first_renders_on(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    args = [a if a != "24" else "200" for a in SMALL]  # long enough to be still running
    first, second = start(*args, "--out", str(out)), start(*args, "--out", str(out))  # two fresh renders
    deadline = time.time() + 120
    while first.poll() is None and second.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    refused, runner = (first, second) if first.poll() is not None else (second, first)
    _, err = refused.communicate(timeout=60)
    one_line((refused.returncode, err), "is being written by another process")
    wait_for_units(out, runner, 1)
    # the first writer holds the lock, mid-run: stopped with its workers (its own process group), which write
    # the units themselves (stopping the parent alone let a worker finish a unit during the check; not waiting
    # until each one had stopped let a worker still running rename a chunk into place: both CI, 2026-12-25)
    stop_group(runner.pid)
    try:
        before = snapshot(out)
        other = [a if a != "2" else "7" for a in args]  # another seed: --overwrite would replace it
        one_line(run(*other, "--out", str(out), "--overwrite"), "is being written by another process")
        assert snapshot(out) == before
    finally:
        os.killpg(runner.pid, signal.SIGCONT)
    res, err = runner.communicate(timeout=300)
    assert runner.returncode == 0 and "rendered" in res, err
    assert check(out) == [] and json.loads((out / "manifest.json").read_text())["config"]["seed"] == 2


def test_a_flipped_byte_in_the_state_array_is_found_and_repaired_value_for_value(
    small: Path, tmp_path: Path
) -> None:
    ds = tmp_path / "ds"
    shutil.copytree(small, ds)
    chunk = ds / "state" / "c" / "0" / "0"  # the one chunk of the states, written at creation
    raw = bytearray(chunk.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    chunk.write_bytes(bytes(raw))
    res = run("dataset", "check", str(ds))
    assert res.returncode == 1 and " state " in res.stdout, res.stdout
    res = run("dataset", "check", str(ds), "--repair")
    assert res.returncode == 1 and "wrote state rows 0-48 again" in res.stdout, res.stdout
    res = run(*SMALL, "--out", str(ds))
    assert res.returncode == 0, res.stdout + res.stderr
    assert check(ds) == [] and np.array_equal(Dataset(ds).state, Dataset(small).state)
    assert hashes(ds) == hashes(small)  # every file as it was before the flip


@pytest.mark.parametrize("fix", ["rerun", "overwrite", "repair"])
def test_a_missing_array_metadata_is_damage_that_a_rerun_repairs_pixel_for_pixel(
    small: Path, tmp_path: Path, fix: str
) -> None:
    ds = tmp_path / "ds"
    shutil.copytree(small, ds)
    (ds / "images" / "zarr.json").unlink()
    res = run("dataset", "check", str(ds))
    assert res.returncode == 1 and "images/zarr.json is missing" in res.stdout, res.stdout + res.stderr
    if fix == "repair":
        res = run("dataset", "check", str(ds), "--repair")
        assert res.returncode == 1 and "wrote images/zarr.json again" in res.stdout, res.stdout + res.stderr
    res = run(*SMALL, "--out", str(ds), *(["--overwrite"] if fix == "overwrite" else []))
    assert res.returncode == 0, res.stdout + res.stderr
    if fix != "repair":  # damaged, not complete: the render itself writes the metadata again
        assert "nothing to do" not in res.stdout and "wrote images/zarr.json again" in res.stdout, res.stdout
    assert check(ds) == [] and np.array_equal(images(ds), images(small))
    assert hashes(ds) == hashes(small)


def test_training_on_a_dataset_missing_its_metadata_is_one_line_naming_the_repair(
    small: Path, tmp_path: Path
) -> None:
    ds = tmp_path / "ds"
    shutil.copytree(small, ds)
    (ds / "images" / "zarr.json").unlink()
    before = snapshot(ds)
    one_line(run("controller", "train", "--data", str(ds), "--out", str(tmp_path / "m")), "--repair")
    assert snapshot(ds) == before and not (tmp_path / "m.pt").exists()


def test_a_trajectories_folder_given_as_a_dataset_is_one_line(tmp_path: Path) -> None:
    traj = tmp_path / "traj"
    assert (
        run("rollout", "--controller", "true", "--n", "2", "--horizon", "1", "--out", str(traj)).returncode
        == 0
    )
    before = snapshot(traj)
    for args in (
        ["dataset", "check", str(traj)],
        ["dataset", "check", str(traj), "--repair"],
        ["dataset", "info", str(traj)],
    ):
        one_line(run(*args), "holds trajectories, not an image dataset")
    from airsim.infra.errors import InputError

    with pytest.raises(InputError, match="holds trajectories, not an image dataset"):
        Dataset(traj)
    assert snapshot(traj) == before


def _file_size_limit(limit: int) -> None:
    interruptible()
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))


def test_a_file_size_limit_during_render_is_one_line_and_the_rerun_resumes(
    small: Path, tmp_path: Path
) -> None:
    out = tmp_path / "ds"
    args = list(SMALL)
    args[args.index("--workers") + 1] = "1"  # the pool: the error comes back from a worker
    res = subprocess.run(
        [str(WORKBENCH), *args, "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=300,
        preexec_fn=lambda: _file_size_limit(16 << 10),  # 16 KiB: the manifest fits, an image chunk does not
    )  # fmt: skip
    one_line(res, "file-size limit (EFBIG")
    assert "16.0 KiB" in res.stderr and "units are done and kept" in res.stderr
    res = run(*SMALL, "--out", str(out))
    assert res.returncode == 0, res.stdout + res.stderr
    assert check(out) == [] and np.array_equal(images(out), images(small))


def test_a_unit_too_large_for_the_codec_is_refused_before_anything_is_written(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    res = run("render", "--runway", "KMWH", "--n", "1", "--resolution", "4096x4096", "--out", str(out))
    one_line(res, "use --unit-size 42 or less")
    assert "2,147,483,631 bytes" in res.stderr and not out.exists()
