"""A worker's reused job child (:func:`pipeline.isolation.run_reused`) gives each work what a
fresh fork gives it (the parent's environment and folder, its own messages, status and peak
memory) and, like a fresh fork, takes a signal or a failure down with that work only."""

from __future__ import annotations

import os
import signal

import pytest

from pipeline import isolation

from test_cli import job_dirs, run_cli


@pytest.fixture(autouse=True)
def _no_child_left():
    yield
    if isolation._reused is not None:
        isolation._reused.close()
        isolation._reused = None


def _whoami(send) -> int:
    send({"kind": "me", "pid": os.getpid(), "env": os.environ.get("EHA_TEST_VALUE"), "cwd": os.getcwd()})
    return 0


def _pid(outcome: isolation.ChildOutcome) -> int:
    return outcome.last("me")["pid"]


def test_works_run_one_after_another_in_one_child_with_the_parents_environment_and_folder(
        tmp_path, monkeypatch):
    monkeypatch.setenv("EHA_TEST_VALUE", "first")
    first = isolation.run_reused(_whoami)
    monkeypatch.setenv("EHA_TEST_VALUE", "second")
    monkeypatch.chdir(tmp_path)
    started = []
    second = isolation.run_reused(_whoami, on_start=started.append)
    assert (first.exit_code, second.exit_code) == (0, 0)
    assert _pid(first) == _pid(second) == started[0] != os.getpid()
    assert first.last("me")["env"] == "first" and second.last("me")["env"] == "second"
    assert second.last("me")["cwd"] == str(tmp_path)
    assert [m["kind"] for m in second.messages] == ["me"]  # its own messages only


def test_each_works_peak_memory_is_its_own():
    def large(send) -> int:
        block = bytearray(300 * 2**20)
        block[::4096] = b"x" * len(block[::4096])  # touched, so resident
        return 0

    big, small = isolation.run_reused(large), isolation.run_reused(lambda send: 0)
    assert big.max_rss_bytes > small.max_rss_bytes + 250 * 2**20
    assert small.max_rss_bytes > 0


def test_a_signal_ends_that_work_only_and_the_next_work_gets_a_new_child():
    before = _pid(isolation.run_reused(_whoami))

    def killed(send) -> int:
        send({"kind": "progress", "nfev": 5})
        os.kill(os.getpid(), signal.SIGKILL)
        return 0

    outcome = isolation.run_reused(killed)
    assert outcome.signal == signal.SIGKILL and outcome.exit_code is None
    assert outcome.last("progress") == {"kind": "progress", "nfev": 5} and outcome.max_rss_bytes > 0
    after = isolation.run_reused(_whoami)
    assert after.exit_code == 0 and _pid(after) != before


def test_a_works_progress_reaches_the_parent_as_its_last_message_only():
    def progressing(send) -> int:
        for nfev in range(1, 101):
            send({"kind": "progress", "nfev": nfev})
        return _whoami(send)

    outcome = isolation.run_reused(progressing)
    # the child's pipe carried its other message; the progress is the last one, from the slot
    assert [m["kind"] for m in outcome.messages] == ["me", "progress"]
    assert outcome.last("progress") == {"kind": "progress", "nfev": 100}
    following = isolation.run_reused(_whoami)  # the same child: the next work's progress is its own
    assert _pid(following) == _pid(outcome) and following.last("progress") is None


def test_a_progress_too_large_for_the_slot_goes_on_the_pipe(monkeypatch):
    monkeypatch.setattr(isolation._ProgressSlot, "HALF", 64)

    def growing(send) -> int:
        send({"kind": "progress", "history": [1.0]})
        send({"kind": "progress", "history": [2.0] * 40})
        return 0

    outcome = isolation.run_reused(growing, generation="a child with a small slot")
    assert outcome.last("progress") == {"kind": "progress", "history": [2.0] * 40}


def test_a_progress_cut_short_leaves_the_one_before_it():
    slot = isolation._ProgressSlot()
    assert slot.last() is None
    slot.put({"nfev": 1})
    # a child killed while it wrote the next one: the other half written, the header not moved
    slot._memory[8 + slot.HALF:8 + slot.HALF + 9] = b'{"nfev": '
    assert slot.last() == {"nfev": 1}
    slot.put({"nfev": 2})
    slot.put({"nfev": 3})
    assert slot.last() == {"nfev": 3}
    slot.clear()
    assert slot.last() is None
    slot.close()


@pytest.mark.parametrize("work, status", [(lambda send: 3, 3), (lambda send: 1 / 0, 1)],
                         ids=["a status", "an exception"])
def test_a_failing_work_ends_its_child_with_its_status(work, status):
    before = _pid(isolation.run_reused(_whoami))
    assert isolation.run_reused(work).exit_code == status
    assert _pid(isolation.run_reused(_whoami)) != before


def test_a_child_gone_between_works_another_generation_or_the_reuse_limit_start_a_new_child(monkeypatch):
    first = _pid(isolation.run_reused(_whoami))
    os.kill(first, signal.SIGKILL)
    second = _pid(isolation.run_reused(_whoami))
    assert second != first
    third = _pid(isolation.run_reused(_whoami, generation="kernels of another kind"))
    assert third != second
    monkeypatch.setattr(isolation, "REUSE_LIMIT", 2)
    assert _pid(isolation.run_reused(_whoami, generation="kernels of another kind")) == third
    assert _pid(isolation.run_reused(_whoami, generation="kernels of another kind")) != third


def test_jobs_of_one_worker_share_a_child_and_each_logs_to_its_own_file(tmp_path):
    """End to end, one worker (n_jobs=1): three jobs run in one reused child, and each job's
    job.log holds its own iterations only (the child's logging is set up for each job)."""
    args = ["-m", "seed=0,1,2", "particles=2", "iterations=3", "duration=0.5", "name=reused",
            "hydra.launcher.n_jobs=1", "hydra.job_logging.formatters.simple.format='%(process)d %(message)s'"]
    proc = run_cli(["run", *args], tmp_path)
    assert proc.returncode == 0, proc.stderr
    dirs = job_dirs(tmp_path / "outputs" / "reused")
    assert len(dirs) == 3
    pids = set()
    for d in dirs:
        lines = (d / "job.log").read_text().splitlines()
        iterations = [line for line in lines if " iteration " in line]
        assert len(iterations) == 3, lines
        pids |= {line.split()[0] for line in iterations}
        assert any(line.endswith(f"ok: {d / 'result.json'}") for line in lines)
        assert not any(other.name in line for line in lines for other in dirs if other != d)
    assert len(pids) == 1  # one child ran the three jobs
