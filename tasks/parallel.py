"""Run independent episode jobs on worker processes (spawned, one torch thread each)."""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from tqdm import tqdm


def run_jobs(
    fn: Callable[[Any], Any],
    jobs: list[Any],
    workers: int,
    initializer: Callable[..., None],
    initargs: tuple = (),
    desc: str = "episodes",
    progress: bool = True,
    postfix: Callable[[list[Any]], str] | None = None,
) -> Iterator[Any]:
    """Yield `fn(job)` results as they finish (unordered when `workers` > 1)."""
    bar = tqdm(total=len(jobs), desc=desc, unit="ep", disable=not progress)
    done: list[Any] = []
    pool = None
    finished = False
    try:
        if workers <= 1 or len(jobs) <= 1:
            initializer(*initargs)
            results: Iterable[Any] = map(fn, jobs)
        else:
            pool = mp.get_context("spawn").Pool(min(workers, len(jobs)), initializer=initializer, initargs=initargs)
            results = pool.imap_unordered(fn, jobs)
        for r in results:
            done.append(r)
            bar.update(1)
            if postfix is not None:
                bar.set_postfix_str(postfix(done))
            yield r
        finished = True
    finally:
        bar.close()
        if pool is not None:
            # after the last job the workers exit on their own (and release what they hold:
            # killed, their semaphores outlive them and the resource tracker warns); on an
            # error or an abandoned generator they are stopped at once
            if finished:
                pool.close()
            else:
                pool.terminate()
            pool.join()
