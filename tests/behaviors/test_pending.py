"""Worker jobs: success, named failure, crash, cancel mid-flight and double cancel, in a
thread and in a spawned process."""

from __future__ import annotations

import time

import pytest

from app.harness import wait_until
from behaviors.pending import Failed, ProcessJob, ThreadJob


def square(x: float, say) -> float:
    say(0.5, "halfway")
    return x * x


def refuse(say) -> None:
    raise Failed("no_grasp", "nothing to hold")


def crash(say) -> None:
    raise ZeroDivisionError("boom")


def slow(seconds: float, say) -> str:
    for i in range(int(seconds * 10)):
        say(i / (seconds * 10), f"step {i}")
        time.sleep(0.1)
    return "finished"


def thread_slow(seconds: float, say, cancelled) -> str:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and not cancelled.is_set():
        time.sleep(0.01)
    return "finished"


@pytest.mark.parametrize("kind", [ThreadJob, ProcessJob])
def test_job_success_and_named_failure(kind):
    fn = square if kind is ProcessJob else (lambda x, say, cancelled: square(x, say))
    job = kind(fn, 3.0)
    wait_until(job.done, 30.0, "job")
    assert job.outcome().ok and job.outcome().value == 9.0
    bad = kind(refuse if kind is ProcessJob else (lambda say, cancelled: refuse(say)))
    wait_until(bad.done, 30.0, "job")
    out = bad.outcome()
    assert not out.ok and out.code == "no_grasp" and out.message == "nothing to hold"


def test_process_job_crash_is_a_named_failure():
    job = ProcessJob(crash)
    wait_until(job.done, 30.0, "job")
    out = job.outcome()
    assert out.code == "internal_error" and "ZeroDivisionError" in out.message


def test_process_job_reports_progress_and_cancels_mid_flight_twice():
    job = ProcessJob(slow, 30.0)
    wait_until(lambda: job.done() or job.progress > 0.0, 30.0, "first progress")
    assert not job.done() and job.message.startswith("step")
    job.cancel()
    job.cancel()  # double cancel: nothing happens
    assert job.done() and job.outcome().code == "canceled"
    wait_until(lambda: not job._proc.is_alive(), 10.0, "worker process ended")


def test_thread_job_cancel_is_idempotent():
    job = ThreadJob(thread_slow, 30.0)
    job.cancel()
    job.cancel()
    assert job.done() and job.outcome().code == "canceled"
    wait_until(lambda: not job._thread.is_alive(), 5.0, "worker thread ended")
