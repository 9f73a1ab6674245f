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


def alive(pid: int) -> bool:
    """Whether `pid` still runs: a zombie (dead, not yet reaped) or a gone process does not."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


def signal_all(pids: list[int], sig: signal.Signals, wait_s: float = 0.0) -> None:
    """Send `sig` to each of `pids`, then wait up to `wait_s` for all of them to end."""
    for pid in pids:
        try:
            os.kill(pid, sig)
        except ProcessLookupError:
            pass
    deadline = time.monotonic() + wait_s
    while any(alive(pid) for pid in pids) and time.monotonic() < deadline:
        time.sleep(0.05)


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
            signal_all(marked(tag), signal.SIGABRT, wait_s=5.0)  # each dumps its stack to the output, and ends
        signal_all(marked(tag), signal.SIGKILL, wait_s=5.0)  # what is left, stragglers of a normal exit too
        proc.wait()
    finished = Finished(proc.returncode, out_path.read_text(), err_path.read_text())
    if hung:
        pytest.fail(
            f"{' '.join(cmd[:4])} ... ran past {timeout:.0f} s; its output ended:\n"
            f"{finished.stdout[-1500:]}\n{finished.stderr[-6000:]}"
        )
    return finished
