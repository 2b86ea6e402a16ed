"""Atomic writes (``pipeline.io``), their last steps done in place or by a job's Finisher."""

from __future__ import annotations

import errno
import os
import threading

import pytest

from pipeline import io
from pipeline.io import Finisher, atomic_path


def _plain_mode(tmp_path) -> int:
    (tmp_path / "plain").write_text("x")
    return (tmp_path / "plain").stat().st_mode & 0o777


def test_a_finished_write_is_in_place_once_the_finisher_waited(tmp_path, monkeypatch):
    target = tmp_path / "trajectory.parquet"
    target.write_text("old")
    go = threading.Event()
    fsync = io._fsync
    monkeypatch.setattr(io, "_fsync", lambda path: go.wait(10) and fsync(path))  # a slow disk
    with Finisher() as finish:
        with atomic_path(target, finish=finish) as tmp:
            tmp.write_text("new")
        assert target.read_text() == "old"  # its last steps wait for the disk, the caller does not
        go.set()
        finish.wait()
        assert target.read_text() == "new"
    assert target.stat().st_mode & 0o777 == _plain_mode(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plain", "trajectory.parquet"]


def test_a_last_step_that_fails_raises_at_wait_and_leaves_the_target_as_it_was(tmp_path, monkeypatch):
    target = tmp_path / "recording.rrd"
    target.write_text("old")

    def full(path):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(io, "_fsync", full)
    with Finisher() as finish:
        with atomic_path(target, finish=finish) as tmp:
            tmp.write_text("new")
        with pytest.raises(OSError) as info:
            finish.wait()
        assert info.value.errno == errno.ENOSPC and io.is_storage_error(info.value)
        finish.wait()  # raised once
    assert target.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["recording.rrd"]


def test_a_block_that_fails_leaves_nothing_to_finish(tmp_path):
    with Finisher() as finish:
        with pytest.raises(ValueError), atomic_path(tmp_path / "a", finish=finish) as tmp:
            tmp.write_text("half")
            raise ValueError
        finish.wait()
    assert list(tmp_path.iterdir()) == []


def test_a_job_whose_artefact_cannot_reach_the_disk_ends_with_a_storage_error_and_no_result(tmp_path, monkeypatch):
    from hydra import compose, initialize_config_dir

    from pipeline import sweep
    from pipeline.config import register_schemas
    from pipeline.job import run_job

    register_schemas()
    with initialize_config_dir(config_dir=str(sweep.CONF_DIR), version_base="1.3"):
        cfg = compose("config", overrides=["particles=2", "iterations=2", "duration=0.5", "runner.isolate=false"])
    fsync = io._fsync

    def full_for_the_trajectory(path):
        if "trajectory" in path.name:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        fsync(path)

    monkeypatch.setattr(io, "_fsync", full_for_the_trajectory)
    with pytest.raises(io.StorageError, match="No space left"):
        run_job(cfg, tmp_path / "job")
    assert not (tmp_path / "job" / "result.json").exists()
    assert not (tmp_path / "job" / "trajectory.parquet").exists()
    assert not list((tmp_path / "job").glob(".*.tmp"))
