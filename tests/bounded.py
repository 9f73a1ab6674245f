"""Run a command, and every process it starts, within a time limit that nothing can outlive.

`subprocess.run(timeout=...)` kills only the direct child. torchrun starts its workers in
sessions of their own and multiprocessing pools fork workers, so after a hang those are left
running, holding the output pipes open, and the test then waits on the pipes for good (a CI run
once stalled 80 minutes so). Here the output goes to files, every descendant carries a marker in
its environment, and past the limit each one dumps its Python stack (faulthandler, on SIGABRT)
into the output and is killed; the test fails with that output.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import pytest

MARKER = "QUART_TEST_RUN"


@dataclass
class Finished:
    returncode: int
    stdout: str
    stderr: str


def marked(tag: str) -> list[int]:
    """The ids of live processes whose environment carries `MARKER=tag` (Linux /proc)."""
    needle = f"{MARKER}={tag}".encode()
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            if needle in (entry / "environ").read_bytes().split(b"\0"):
                found.append(int(entry.name))
        except OSError:  # gone meanwhile, or not ours
            continue
    return found


def signal_all(pids: list[int], sig: signal.Signals) -> None:
    for pid in pids:
        try:
            os.kill(pid, sig)
        except ProcessLookupError:
            pass


def run_bounded(cmd: list[str], log_dir: Path, timeout: float, env: dict | None = None) -> Finished:
    """`cmd`'s exit status and output; past `timeout` seconds the test fails with every process
    of the run's Python stacks, and none of them is left running."""
    tag = uuid.uuid4().hex
    env = {**(os.environ if env is None else env), MARKER: tag, "PYTHONFAULTHANDLER": "1"}
    log_dir.mkdir(parents=True, exist_ok=True)
    out_path, err_path = log_dir / "stdout.txt", log_dir / "stderr.txt"
    with out_path.open("w") as out, err_path.open("w") as err:
        proc = subprocess.Popen(cmd, env=env, stdout=out, stderr=err)
        try:
            proc.wait(timeout=timeout)
            hung = False
        except subprocess.TimeoutExpired:
            hung = True
            signal_all(marked(tag), signal.SIGABRT)  # each dumps its stack to the output
            time.sleep(3)
        signal_all(marked(tag), signal.SIGKILL)  # stragglers too, after a normal exit
        proc.wait()
    finished = Finished(proc.returncode, out_path.read_text(), err_path.read_text())
    if hung:
        pytest.fail(
            f"{' '.join(cmd[:4])} ... ran past {timeout:.0f} s; its output ended:\n"
            f"{finished.stdout[-1500:]}\n{finished.stderr[-6000:]}"
        )
    return finished
