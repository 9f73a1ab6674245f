"""tasks.parallel.run_jobs: every result comes back, and no worker outlives the call."""

import math
import multiprocessing as mp
import os
import sys
from pathlib import Path

import pytest

from tasks.parallel import run_jobs
from tests.bounded import alive, run_bounded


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
    res = run_bounded([sys.executable, str(script)], tmp_path / "logs", timeout=120, env=env)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.strip() == "[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]"
    assert "leaked semaphore" not in res.stderr, res.stderr[-2000:]


HANGS_IN_ITS_OWN_SESSION = """
import subprocess, sys, time
child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"], start_new_session=True)
print(child.pid, flush=True)
child.wait()
"""


def test_a_hung_run_fails_with_its_stacks_and_leaves_no_process(tmp_path):
    """What the torchrun test relies on: a grandchild in a session of its own (as torchrun starts
    its workers) is found, made to dump its stack, and killed when the run overstays."""
    script = tmp_path / "hang.py"
    script.write_text(HANGS_IN_ITS_OWN_SESSION)
    with pytest.raises(pytest.fail.Exception, match="ran past 5 s") as failed:
        run_bounded([sys.executable, str(script)], tmp_path / "logs", timeout=5)
    assert "Fatal Python error: Aborted" in str(failed.value)  # the stack dump came back
    grandchild = int((tmp_path / "logs" / "stdout.txt").read_text().split()[0])
    assert not alive(grandchild)  # gone, or only a zombie
