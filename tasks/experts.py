"""Scripted experts: privileged-state planners that command the frozen walker at 50 Hz.

Each expert reads the task's privileged state (never the image) and returns a 12-d
command: waypoint following with obstacle detours, timing around moving obstacles,
lowering the body under the crawl bar, and pitching nose-down to tip the ball into the
tray. They are the data source for every learned stage, so they are deliberately
simple, deterministic and easy to read.
"""

from __future__ import annotations

import numpy as np

from locomotion import commands as cmds
from tasks.base import Task
from tasks.go_avoid import BAR_KINDS

CRUISE_SPEED = 0.7
ROBOT_RADIUS = 0.35
ROBOT_HALF_LENGTH = 0.3
ROBOT_HALF_WIDTH = 0.2


def wrap(angle: float) -> float:
    return (angle + np.pi) % (2 * np.pi) - np.pi


def drive_to(
    xy: np.ndarray,
    yaw: float,
    target: np.ndarray,
    stop_dist: float = 0.0,
    speed: float = CRUISE_SPEED,
    face: float | None = None,
) -> tuple[float, float, float]:
    """(vx, vy, wz) towards `target`, slowing near it; optionally turn to heading `face` at the end."""
    rel = target - xy
    dist = float(np.linalg.norm(rel))
    bearing = wrap(float(np.arctan2(rel[1], rel[0])) - yaw)
    remaining = dist - stop_dist
    if remaining <= 0.05:
        wz = 1.5 * wrap(face - yaw) if face is not None else 0.0
        return 0.0, 0.0, float(np.clip(wz, -1.0, 1.0))
    vx = min(speed, 1.0 * remaining + 0.15) * max(0.0, np.cos(bearing)) ** 2
    wz = float(np.clip(2.0 * bearing, -1.0, 1.0))
    # small lateral correction in the heading frame keeps straight approaches tight
    lateral = float(np.sin(bearing) * dist)
    vy = float(np.clip(0.8 * lateral, -0.25, 0.25)) if abs(bearing) < 0.5 else 0.0
    return vx, vy, wz


def detour(xy: np.ndarray, goal: np.ndarray, obstacles: list[np.ndarray], clearance: float) -> np.ndarray:
    """Next point to head for: `goal`, or a point beside the first obstacle blocking the segment."""
    seg = goal - xy
    length = float(np.linalg.norm(seg))
    if length < 1e-6:
        return goal
    direction = seg / length
    normal = np.array([-direction[1], direction[0]])
    best, best_s = None, np.inf
    for obs in obstacles:
        rel = obs - xy
        s = float(rel @ direction)
        d = float(rel @ normal)
        if 0.0 < s < length and abs(d) < clearance and s < best_s:
            best, best_s = (obs, d), s
    if best is None:
        return goal
    obs, d = best
    side = -1.0 if d >= 0 else 1.0  # pass on the side away from the obstacle
    return obs + side * normal * (clearance + 0.15) - direction * 0.1


class Expert:
    """Base: subclasses implement `plan(task, priv) -> (vx, vy, wz, posture overrides)`.

    The raw plan is a feedback law on noisy state; the command stream is low-passed
    (first order, `smoothing` per 50 Hz step, about 70 ms) so that it is smooth, as a
    planner's output should be and as the ACD tokenizer can compress.
    """

    smoothing = 0.25

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.phase = "go"
        self._command: np.ndarray | None = None

    def walks_on_for_good(self, task: Task) -> bool:
        """Whether a walk-on after a stop stays right however late it comes (`Hesitation` applies)."""
        return True

    def act(self, task: Task, steps: int = 1) -> np.ndarray:
        """The next command for the state now. `steps` > 1: the low-pass advances that many
        50 Hz steps towards this state's plan at once (an expert that answers only now and
        then, behind a planner's latency, catches up on the steps it did not answer)."""
        priv = task.privileged()
        vx, vy, wz, extra = self.plan(task, priv)
        raw = cmds.make_command("trot", vx=vx, vy=vy, wz=wz, **extra)
        if self._command is None:
            self._command = raw
        else:
            cont = [i for i in range(cmds.COMMAND_DIM) if i not in cmds.DISCRETE_DIMS]
            gain = 1.0 - (1.0 - self.smoothing) ** max(1, steps)
            self._command = self._command.copy()
            self._command[cont] += gain * (raw[cont] - self._command[cont])
            self._command[list(cmds.DISCRETE_DIMS)] = raw[list(cmds.DISCRETE_DIMS)]
        return self._command.copy()

    def plan(self, task: Task, priv: dict) -> tuple[float, float, float, dict]:
        raise NotImplementedError

    @staticmethod
    def pose(priv: dict) -> tuple[np.ndarray, float]:
        s = priv["robot"]
        return s.position[:2].copy(), s.yaw


class GoToExpert(Expert):
    stop_dist = 0.7

    def plan(self, task, priv):
        xy, yaw = self.pose(priv)
        goal = priv["target_xy"]
        waypoint = detour(xy, goal, priv.get("obstacles", []), clearance=0.4 + ROBOT_RADIUS)
        stop = self.stop_dist if waypoint is goal else 0.0
        vx, vy, wz = drive_to(xy, yaw, waypoint, stop_dist=stop)
        return vx, vy, wz, {}


class DistinguishExpert(Expert):
    def plan(self, task, priv):
        xy, yaw = self.pose(priv)
        board = priv["target_xy"]
        standoff = board - np.array([priv["stop_distance"], 0.0])
        waypoint = detour(xy, standoff, priv["obstacles"], clearance=0.35 + ROBOT_RADIUS)
        vx, vy, wz = drive_to(xy, yaw, waypoint, face=float(np.arctan2(*(board - xy)[::-1])))
        return vx, vy, wz, {}


class GoThroughExpert(Expert):
    def plan(self, task, priv):
        xy, yaw = self.pose(priv)
        gate = priv["gate_xy"]
        before = gate - np.array([0.9, 0.0])
        if self.phase == "go" and (np.linalg.norm(xy - before) < 0.25 or xy[0] > before[0]):
            self.phase = "through"
        if self.phase == "go":
            vx, vy, wz = drive_to(xy, yaw, before, speed=0.6)
            return vx, vy, wz, {}
        # line up on the gate axis: hold heading +x, correct laterally with vy
        vx = 0.5 if abs(xy[1] - gate[1]) < 0.15 else 0.25
        vy = float(np.clip(-1.5 * (xy[1] - gate[1]), -0.3, 0.3))
        wz = float(np.clip(-2.0 * wrap(yaw), -1.0, 1.0))
        return vx, vy, wz, {}


class CrawlExpert(Expert):
    low_height = 0.20

    def plan(self, task, priv):
        xy, yaw = self.pose(priv)
        bar_x = priv["bar_x"]
        near = bar_x - 1.0 < xy[0] < bar_x + 0.6
        vx, vy, wz = drive_to(xy, yaw, priv["target_xy"], speed=0.35 if near else 0.6)
        if near:
            wz = float(np.clip(-2.0 * wrap(yaw), -1.0, 1.0))
        height = self.low_height if near else cmds.COMMAND_NOMINAL[cmds.IDX["body_height"]]
        return vx, vy, wz, {"body_height": height}


class UnloadExpert(Expert):
    land_offset = 0.285  # the ball lands this far ahead of the carrier's front edge (measured)

    def plan(self, task, priv):
        xy, yaw = self.pose(priv)
        tray = priv["target_xy"]
        reach = priv["carrier_front"] + self.land_offset
        approach = tray - np.array([reach + 0.8, 0.0])
        dump_at = tray - np.array([reach, 0.0])
        if self.phase == "go" and (np.linalg.norm(xy - approach) < 0.25 or xy[0] > approach[0]):
            self.phase = "align"
        if self.phase == "go":
            target = detour(xy, approach, priv["obstacles"], clearance=0.3 + ROBOT_RADIUS)
            vx, vy, wz = drive_to(xy, yaw, target, speed=0.6)
            return vx, vy, wz, {}
        if self.phase == "align":
            err = dump_at - xy
            c, s = np.cos(yaw), np.sin(yaw)
            ex, ey = c * err[0] + s * err[1], -s * err[0] + c * err[1]
            if abs(ex) < 0.03 and abs(ey) < 0.05 and abs(wrap(yaw)) < 0.08:
                self.phase = "dump"
            else:
                return (
                    float(np.clip(1.2 * ex, -0.25, 0.3)),
                    float(np.clip(1.5 * ey, -0.25, 0.25)),
                    float(np.clip(-2.0 * wrap(yaw), -0.6, 0.6)),
                    {},
                )
        return 0.0, 0.0, float(np.clip(-2.0 * wrap(yaw), -0.5, 0.5)), {"pitch": 0.4}


class GoAvoidExpert(Expert):
    """Static obstacle: detour. Sliding or released bar: wait at a stand-off until the crossing is clear.
    Rolling ball: walk on while it rests beside the path; once it rolls, stop until it has passed."""

    standoff = 1.0  # m before the crossing line (sliding bar)
    safety = 0.25  # extra lateral clearance to the obstacle's extent when crossing

    def walks_on_for_good(self, task):
        # the sliding bar comes back: its walk-on is a window that a hesitation closes, and
        # standing past it, out of the bar's sight, is labelled "walk on" (BENCHMARKS.md, "Hesitation")
        return task.layout["kind"] != "sliding_bar"

    def plan(self, task, priv):
        xy, yaw = self.pose(priv)
        goal = priv["target_xy"]
        if not priv["moving"]:
            waypoint = detour(xy, goal, priv["obstacles"], clearance=0.36 + ROBOT_RADIUS)
            vx, vy, wz = drive_to(xy, yaw, waypoint, stop_dist=0.0 if waypoint is not goal else 0.6)
            return vx, vy, wz, {}
        cross_x = task.layout["cross_x"]
        line_y = goal[1] * cross_x / goal[0]
        vx, vy, wz = drive_to(xy, yaw, goal, stop_dist=0.6)
        if xy[0] > cross_x + 0.5:
            return vx, vy, wz, {}  # past the crossing: just go
        if priv["kind"] == "rolling_ball":  # a ball at rest beside the path is no threat
            rolling = np.linalg.norm(priv["moving"][0]["vel"]) >= 0.05
            if rolling and not self.crossing_clear(task, priv, xy, cross_x, line_y):
                return 0.0, 0.0, wz, {}  # stop where we are until it has passed
            return vx, vy, wz, {}
        if xy[0] < cross_x - self.standoff + 0.05:
            return vx, vy, wz, {}  # far from the crossing: just go
        if not self.crossing_clear(task, priv, xy, cross_x, line_y):
            return 0.0, 0.0, wz, {}  # hold at the stand-off line
        return CRUISE_SPEED, vy, wz, {}

    def crossing_clear(self, task, priv, xy, cross_x, line_y) -> bool:
        """Will the obstacle stay clear of the robot's path while the robot's body overlaps its lane?"""
        obstacle = priv["moving"][0]
        hx, hy = obstacle["half_extent"]
        t_in = max(0.0, (cross_x - hx - ROBOT_HALF_LENGTH - xy[0]) / CRUISE_SPEED)
        t_out = (cross_x + hx + ROBOT_HALF_LENGTH - xy[0]) / CRUISE_SPEED + 0.4
        for dt in np.linspace(t_in, t_out, 25):
            if task.layout["kind"] in BAR_KINDS:  # a bar's path is known ahead (a released one's once released)
                p = task._bar_pos(task.world.time + dt)[:2]
            else:
                p = obstacle["pos"] + obstacle["vel"] * dt
            if abs(p[1] - line_y) < hy + ROBOT_HALF_WIDTH + self.safety:
                return False
        return True


class CommandNoise:
    """Temporally correlated noise on the executed velocity commands (DART-style data collection).

    Why: an expert that never leaves its nominal path teaches a planner nothing about
    getting back onto it, and a learned planner always drifts off it. Executing the
    expert's command plus this noise makes the robot wander; the recorded label stays the
    expert's clean command, so the data shows how to recover (Laskey et al., DART, 2017).
    An Ornstein-Uhlenbeck process per velocity dim (stationary std `scale * SIGMA`,
    correlation time `TAU_S`), seeded per episode.
    """

    DIMS = (cmds.IDX["vx"], cmds.IDX["vy"], cmds.IDX["wz"])
    SIGMA = np.array([0.15, 0.10, 0.35])  # m/s, m/s, rad/s at scale 1
    TAU_S = 0.6

    def __init__(self, scale: float, seed: int, dt: float = 0.02) -> None:
        if scale < 0:
            raise ValueError(f"noise scale must be >= 0, got {scale}")
        self.scale = scale
        self.rng = np.random.default_rng([seed, 0xDA27])
        self.decay = float(np.exp(-dt / self.TAU_S))
        self.state = self.rng.normal(size=3) * self.SIGMA * scale

    def __call__(self, command: np.ndarray) -> np.ndarray:
        if self.scale == 0:
            return command
        kick = self.rng.normal(size=3) * self.SIGMA * self.scale * np.sqrt(1 - self.decay**2)
        self.state = self.decay * self.state + kick
        out = command.copy()
        out[list(self.DIMS)] += self.state
        return out


class Hesitation:
    """Executes "stand" for a while after the expert decides to walk on (recovery data for stopping).

    Why: a learned planner that stops for an obstacle stops later and longer than the expert,
    so it looks at scenes the expert never stood in: go_avoid's rolling ball gone, the path
    clear. The expert walks on at once there, so no such frame carries a label, and the
    shipped quart-online-10 stands on until the episode times out (BENCHMARKS.md, "A second
    frame"; `scripts/stand_probe.py`). With this perturbation the robot keeps standing for a
    drawn 0 to `max_s` seconds the first time in an episode that the expert's label turns
    from standing to walking; the label stays the expert's "walk on", so the data shows what
    to do after standing too long (DART's idea, applied to the stop; Laskey et al., 2017).
    Once per episode, and not where `Expert.walks_on_for_good` is False (the sliding bar, which
    comes back: its walk-on is a window that a hesitation closes). Tried and not shipped: the
    planners trained with it stood more, not less (BENCHMARKS.md, "Hesitation").

    Standing: the label's planar speed |vx| + |vy| below `STAND_SPEED` for at least
    `MIN_STAND_S`. While hesitating the executed command is the label with vx = vy = 0 (its
    turn, gait and posture kept). Seeded per episode.
    """

    STAND_SPEED = 0.1  # m/s
    MIN_STAND_S = 0.3

    def __init__(self, max_s: float, seed: int) -> None:
        if max_s < 0:
            raise ValueError(f"hesitation must be >= 0 s, got {max_s}")
        self.max_s = max_s
        self.rng = np.random.default_rng([seed, 0x5717])
        self.stood_since: float | None = None
        self.hold_until = -np.inf
        self.count = 0  # hesitations in this episode (0 or 1)
        self.total_s = 0.0

    def __call__(self, label: np.ndarray, executed: np.ndarray, now: float) -> np.ndarray:
        """The command to execute at sim time `now` for the expert's `label` (`executed`: after other noise)."""
        if self.max_s == 0:
            return executed
        standing = abs(label[cmds.IDX["vx"]]) + abs(label[cmds.IDX["vy"]]) < self.STAND_SPEED
        if standing:
            if self.stood_since is None:
                self.stood_since = now
        elif self.stood_since is not None:
            if now - self.stood_since >= self.MIN_STAND_S - 1e-9 and self.count == 0:
                wait = float(self.rng.uniform(0.0, self.max_s))
                self.hold_until = now + wait
                self.count += 1
                self.total_s += wait
            self.stood_since = None
        if now < self.hold_until:
            out = executed.copy()
            out[[cmds.IDX["vx"], cmds.IDX["vy"]]] = 0.0
            return out
        return executed


EXPERTS: dict[str, type[Expert]] = {
    "go_to": GoToExpert,
    "distinguish": DistinguishExpert,
    "go_through": GoThroughExpert,
    "crawl": CrawlExpert,
    "unload": UnloadExpert,
    "go_avoid": GoAvoidExpert,
}


def make_expert(task_name: str) -> Expert:
    if task_name not in EXPERTS:
        raise ValueError(f"no expert for task {task_name!r}; choose from {sorted(EXPERTS)}")
    return EXPERTS[task_name]()
