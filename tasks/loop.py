"""The closed loop: a planner queried asynchronously while the walker runs at 50 Hz.

A query issued at simulated time t with the observation at t returns its commands at
t + L (L from the latency model). Until then the robot keeps executing the rest of the
previous chunk; when that runs out it holds the last command (``hold="last"``) or stops
in place (``hold="stop"``: nominal posture, zero velocity). The next query is issued as
soon as the previous answer arrives (at most one query per 50 Hz step), so a slow
planner acts on stale images. A fresh answer replaces what is left of the previous
chunk; with zero latency the planner is therefore re-queried every control step.

A planner with an `expect_latency(seconds)` method is told the latency of its answers: at
the episode's start the latency model's figure for its `tokens_per_query` (0 s of wall
time for `measured`), then after every query that query's latency. A latency-reading planner
(`vla`, `model.latency_input_steps`) plans that far ahead; the others ignore it.

A planner with `previous_frame_steps` = k > 0 (`vla`, `model.previous_frame_steps`) also gets
`obs["previous_image"]`, the egocentric frame k steps before the query (the current frame
in the first k steps). Rendering is what costs, so the loop renders only the frames a query
will ask for: an answer due in at least k steps has its next query's earlier frame rendered
k steps before it arrives; one due sooner (queries closer than k steps apart) has every step
rendered. Only where the answers' delay drops below k steps from one query to the next
(`measured` latency) is the frame then missing; the newest older one stands in.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from locomotion import commands as cmds
from locomotion import constants as LC
from tasks.base import Task


class Planner(Protocol):
    """What the loop needs from a planner (expert or learned)."""

    name: str

    def reset(self, task: Task) -> None: ...

    def act(self, obs: dict[str, Any], task: Task) -> tuple[np.ndarray, dict[str, Any]]:
        """Return (commands [N, 12] in physical units, info with at least 'tokens' and 'wall_time_s')."""
        ...


LatencyFn = Callable[[dict[str, Any]], float]


def no_latency(info: dict[str, Any]) -> float:
    return 0.0


@dataclass
class EpisodeResult:
    task: str
    split: str
    seed: int
    instruction: str
    success: bool
    failure: str | None
    steps: int
    sim_time: float
    queries: int
    commands_executed: int
    held_steps: int
    query_times: list[float] = field(default_factory=list)
    arrival_times: list[float] = field(default_factory=list)
    record: dict[str, Any] = field(default_factory=dict)

    @property
    def command_rate_hz(self) -> float:
        """Fresh planner commands executed per simulated second."""
        return self.commands_executed / max(self.sim_time, 1e-9)


def run_episode(
    task: Task,
    planner: Planner,
    seed: int,
    latency: LatencyFn = no_latency,
    hold: str = "last",
    image_every: int = 0,
    on_step: Callable[[Task, np.ndarray, dict, dict], None] | None = None,
    max_steps: int | None = None,
) -> EpisodeResult:
    """Run one episode (or `max_steps` of it); `image_every` > 0 records every k-th egocentric image.

    `on_step(task, command, obs, event)` is called after every control step; `event` tells
    whether an answer arrived this step, whether the command was fresh or held, the chunk
    index and how many of its commands are left.
    """
    if hold not in ("last", "stop"):
        raise ValueError("hold must be 'last' or 'stop'")
    obs = task.reset(seed)
    planner.reset(task)
    expect = getattr(planner, "expect_latency", None)
    if expect is not None:
        expect(float(latency({"tokens": getattr(planner, "tokens_per_query", 0), "wall_time_s": 0.0})))
    lag = int(getattr(planner, "previous_frame_steps", 0) or 0)
    frames: dict[int, np.ndarray] = {}  # step -> egocentric frame, kept for the queries' earlier frames
    render_at = -1  # with lag > 0: the step whose frame the next query will ask for
    render_every = True  # ... or every step, while answers come less than lag steps apart
    queue: list[np.ndarray] = []
    pending: tuple[float, np.ndarray] | None = None
    last_command = cmds.make_command("trot")
    stop_command = cmds.make_command("trot")
    rec: dict[str, list] = {
        "commands": [],
        "proprio": [],
        "position": [],
        "yaw": [],
        "images": [],
        "image_steps": [],
        "fresh": [],
    }
    queries = executed = held = 0
    query_times: list[float] = []
    arrivals: list[float] = []
    info = task.last
    step = 0
    while True:
        t = task.world.time
        arrived_before = len(arrivals)
        if pending is not None and t + 1e-9 >= pending[0]:
            queue, pending = list(pending[1]), None  # a fresh answer replaces what is left of the old chunk
            arrivals.append(t)
        if lag and task.render_images and (render_every or step == render_at or pending is None):
            frames[step] = obs["image"]
        if pending is None:  # the next query starts as soon as the previous answer has arrived
            if lag and task.render_images:
                obs["previous_image"] = _earlier_frame(frames, step - lag, obs["image"])
            commands, qinfo = planner.act(obs, task)
            commands = np.atleast_2d(np.asarray(commands, dtype=np.float64))
            if commands.shape[-1] != cmds.COMMAND_DIM or commands.shape[0] < 1:
                raise ValueError(f"planner {planner.name!r} returned commands of shape {commands.shape}")
            delay = max(0.0, float(latency(qinfo)))
            pending = (t + delay, commands)
            if lag:  # the next query comes at the answer's arrival, `due` steps on
                due = max(0, math.ceil(delay / LC.CONTROL_DT - 1e-6))
                render_every, render_at = due < lag, step + due - lag
                frames = {s: f for s, f in frames.items() if s >= step - lag}
            if expect is not None:
                expect(delay)
            queries += 1
            query_times.append(t)
            if t + 1e-9 >= pending[0]:  # zero latency: usable in this very step
                queue, pending = list(pending[1]), None
                arrivals.append(t)
        if queue:
            command = queue.pop(0)
            executed += 1
            fresh = True
        else:
            command = last_command if hold == "last" else stop_command
            held += 1
            fresh = False
        last_command = command
        if image_every and step % image_every == 0 and task.render_images:
            rec["images"].append(obs["image"])
            rec["image_steps"].append(step)
        rec["proprio"].append(obs["proprio"])
        obs, info = task.step(command)
        rec["commands"].append(task.world.command.copy())
        s = task.world.state()
        rec["position"].append(s.position.copy())
        rec["yaw"].append(s.yaw)
        rec["fresh"].append(fresh)
        if on_step is not None:
            on_step(
                task,
                command,
                obs,
                {
                    "arrived": len(arrivals) > arrived_before,
                    "fresh": fresh,
                    "chunk": len(arrivals) - 1,
                    "left_in_chunk": len(queue),
                },
            )
        step += 1
        if info.done or (max_steps is not None and step >= max_steps):
            break
    return EpisodeResult(
        task=task.name,
        split=task.split,
        seed=seed,
        instruction=task.instruction,
        success=info.success,
        failure=info.failure,
        steps=step,
        sim_time=task.world.time,
        queries=queries,
        commands_executed=executed,
        held_steps=held,
        query_times=query_times,
        arrival_times=arrivals,
        record=rec,
    )


def _earlier_frame(frames: dict[int, np.ndarray], want: int, current: np.ndarray) -> np.ndarray:
    """The frame rendered at step `want`; else the newest one before it; else (none yet) `current`."""
    if want in frames:
        return frames[want]
    older = [s for s in frames if s < want]
    return frames[max(older)] if older else current


class ExpertPlanner:
    """The scripted expert behind the planner interface: by default one command per query.

    With `noise` > 0 the executed command is the expert's plus `CommandNoise` (DART-style
    recovery data) whose scale each episode draws uniformly from [0, noise] (seeded by the
    episode), so the data spans clean to strongly perturbed runs; `labels` keeps the
    expert's clean commands, one per query, which is what a dataset records as the target.

    With `hesitate` > 0 s the robot also keeps standing for a drawn 0 to `hesitate` seconds
    the first time the expert walks on after a stop (`tasks.experts.Hesitation`, recovery data for
    a planner that stops too long); the labels stay the expert's.

    `tokens_per_query` and `chunk` make it answer the way a learned planner of that shape
    would: each answer costs that many tokens (what a latency profile charges) and holds
    `chunk` copies of the command for the state at the query. Perfect perception, no
    foresight: behind a planner's latency it measures how much a task punishes that latency
    alone (`scripts/lagged_expert.py`; BENCHMARKS.md, "A ball no planner can foresee").
    """

    name = "expert"

    def __init__(self, noise: float = 0.0, tokens_per_query: int = 0, chunk: int = 1, hesitate: float = 0.0) -> None:
        if tokens_per_query < 0 or chunk < 1:
            raise ValueError(f"need tokens_per_query >= 0 and chunk >= 1, got {tokens_per_query}, {chunk}")
        from tasks.experts import CommandNoise, Hesitation, make_expert

        self._make = make_expert
        self._noise_cls = CommandNoise
        self._hesitation_cls = Hesitation
        self.noise_scale = noise
        self.hesitate = hesitate
        self.tokens_per_query = tokens_per_query
        self.chunk = chunk
        self.expert = None
        self.noise = None
        self.hesitation = None
        self.labels: list[np.ndarray] = []
        self._last_query: float | None = None

    def reset(self, task: Task) -> None:
        self.expert = self._make(task.name)
        draw = float(np.random.default_rng([task.seed, 0x5CA1E]).uniform()) if self.noise_scale else 0.0
        self.noise = self._noise_cls(self.noise_scale * draw, task.seed)
        self.hesitation = self._hesitation_cls(self.hesitate if self.expert.walks_on_for_good(task) else 0.0, task.seed)
        self.labels = []
        self._last_query: float | None = None

    def act(self, obs, task):
        # between two answers the expert's low-pass catches up on the 50 Hz steps it skipped,
        # as a planner trained on its per-step labels would (one step per query when queried every step)
        now = task.world.time
        steps = 1 if self._last_query is None else max(1, round((now - self._last_query) / LC.CONTROL_DT))
        self._last_query = now
        label = self.expert.act(task, steps)
        self.labels.append(label)
        executed = self.hesitation(label, self.noise(label), now)
        commands = np.repeat(executed[None, :], self.chunk, axis=0)
        return commands, {"tokens": self.tokens_per_query, "wall_time_s": 0.0}
