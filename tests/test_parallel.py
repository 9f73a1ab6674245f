"""tasks.parallel.run_jobs: every result comes back, and no worker outlives the call."""

import math
import multiprocessing as mp
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tasks.parallel import run_jobs


def test_workers_return_every_result_and_exit():
    out = sorted(run_jobs(math.sqrt, [0.0, 1.0, 4.0, 9.0, 16.0], 2, os.getpid, progress=False))
    assert out == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert mp.active_children() == []


def test_an_abandoned_run_stops_its_workers():
    results = run_jobs(math.sqrt, [float(k) for k in range(50)], 2, os.getpid, progress=False)
    assert next(results) >= 0.0
    results.close()  # the caller stops early (e.g. an interrupt): the pool is terminated and reaped
    assert mp.active_children() == []


def test_a_failing_job_raises_and_stops_its_workers():
    with pytest.raises(ValueError, match="math domain error"):
        list(run_jobs(math.sqrt, [1.0, -1.0, 4.0], 2, os.getpid, progress=False))
    assert mp.active_children() == []


WORKER_WITH_A_LOCK = """
import math, multiprocessing as mp
from tasks.parallel import run_jobs

LOCKS = []

def init():
    LOCKS.append(mp.get_context("spawn").Lock())  # a named semaphore, as tqdm and torch make

if __name__ == "__main__":
    print(sorted(run_jobs(math.sqrt, [1.0, 4.0, 9.0, 16.0, 25.0, 36.0], 2, init, progress=False)))
"""


def test_finished_workers_release_their_semaphores(tmp_path):
    """Killed instead of closed, a worker's semaphores outlive it and the resource tracker
    warns of leaked semaphores when the evaluation exits (it did after `tasks.evaluate` on
    every task; whether a killed worker leaks depends on timing: 2 of 3 runs here)."""
    script = tmp_path / "jobs.py"
    script.write_text(WORKER_WITH_A_LOCK)
    root = str(Path(__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": root + os.pathsep + os.environ.get("PYTHONPATH", "")}
    res = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120, env=env)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.strip() == "[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]"
    assert "leaked semaphore" not in res.stderr, res.stderr[-2000:]
