"""go_avoid: reach the target while avoiding an obstacle, static or moving into the path.

Obstacles: a static block near the straight line to the target, a ball that starts
rolling across the path when the robot comes near, or a bar (mocap) that either slides back
and forth across it (`--go-avoid-bar sliding`) or rests beside it and is released across it
as the ball is (`--go-avoid-bar released`). Touching the obstacle fails; reaction time
decides the moving cases.

The ball waits at rest beside the path, on the robot's left, in view of its camera, and
rolls across the path once the robot, at the speed it is moving, would reach the meeting
point (its base `BALL_MEET_SHORT` short of the ball's lane, its front already in the
ball's path) within `release_time`; that time is drawn per episode (`BALL_RELEASE_TIME`)
and nothing in the scene shows it, meant so that no planner can foresee the release: it
has to see the ball move and stop in time. The ball rolls at the speed that brings it to the path
line in `release_time`, so it meets a robot that keeps its speed, fast or slow: creeping
towards the ball buys no time to react (a slow robot is released on nearer). A robot that
stands still never releases the ball and times out. 0.7-0.95 s is short enough that the
expert behind quart's latency under fuyu-8b (0.5 s, one command per answer) runs into the
ball and behind quart-online-10's (0.2 s, ten commands per answer; 0.16 s since its tokenizer
writes three tokens) stops in time; 1.0 s
lets half the late answers through (`scripts/lagged_expert.py`, BENCHMARKS.md). The learned
planners lose about half the balls alike (quart-online-10 also without latency): in one
64x64 frame the roll shows only as the ball's displacement from where it rested.
But the release point is foreseeable after all: a robot at cruise speed is always released
0.8-1.0 m before the ball's lane, and both learned planners stop there on frames taken
before the roll (scripts/ball_approach.py, BENCHMARKS.md "Anticipated balls"), so the ball
tests anticipation more than reaction. So since the thirtieth session the scene has K =
`DEFAULT_BALL_COUNT` (3) look-alike balls beside the path of which a drawn one rolls, so that
where it rolls is not in the frame (`set_ball_release(count=1)`, `--go-avoid-balls 1`: the one
ball of the earlier sessions); the shipped planners were trained on the row.
The bar (since the thirty-eighth session released by default, `set_bar(motion="released")`,
`--go-avoid-bar released`; `--go-avoid-bar sliding` gives the bar of the earlier sessions;
BENCHMARKS.md "A released bar, trained on", "The released bar by default"): the sliding bar
sweeps back and forth, so a planner trained on latency-shifted labels learns to foresee it,
and the learned quart passed as many sliding bars as quart-online-10. The released bar rests
`BAR_REST` beside the path and is released by the ball's rule (its own release time drawn per
episode, nothing in the scene showing it); it crosses the path line `release_time` after its
release and rests as far on the other side: only seeing it move tells when. The shipped
quart-online-10 and quart were trained on it.
Why this form (since 2026-12-16, seventeenth session; BENCHMARKS.md, "A ball released on
time to reach"): the sixteenth session's ball was released at a distance drawn from
1.0-1.4 m, which left a robot at cruise speed 0.7-1.3 s to stop: enough for quart's 0.5 s
answers (the learned quart dodged 28 of 36 balls), and a robot that slowed down before the
ball had longer still. (The proxy that then said a 0.5 s expert loses two balls in three
advanced the expert's low-pass one 50 Hz step per answer, so it braked over seconds;
`tasks.loop.ExpertPlanner` now catches up on the skipped steps.) Before that, the ball was
released at a fixed point ahead of a stand-off where the expert always stopped and waited,
so "stop 1.4 m before the ball" was learnable from position alone, and before that
(seventh session) it rolled in from out of the camera's view.
"""

from __future__ import annotations

import argparse
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

from locomotion import constants as LC
from tasks.base import Task
from tasks.go_to import SUCCESS_RADIUS
from tasks.scene import GEOM, OBJ, add_shape, geom_ids, touching
from tasks.vocab import colors_for, shapes_for

OBSTACLE_KINDS = ("static", "rolling_ball", "sliding_bar")
BALL_RADIUS = 0.15
BALL_OFFSET = (0.5, 0.6)  # m left of the path at rest: clear of the robot's lane, in view until release
BALL_RELEASE_TIME = (0.7, 0.95)  # s the robot, at its speed, is from the meeting point when the ball starts rolling
BALL_MEET_SHORT = 0.3  # m: the robot's base this far short of the ball's lane has its front in the ball's path
# balls beside the path, one of them (drawn per episode) rolls; the CLIs' default. Three since the
# thirtieth session (2026-12-18): with one ball both learned planners stopped where it usually rolls
# before it rolled; with a row only seeing the roll tells (BENCHMARKS.md, "Anticipated balls",
# "The row of balls by default"). `--go-avoid-balls 1` gives the one ball of the earlier sessions.
DEFAULT_BALL_COUNT = 3
BALL_COUNT = DEFAULT_BALL_COUNT  # as built in this process: `set_ball_release(count=...)`
BALL_SPACING = 0.7  # m between neighbouring balls' lanes when there are several
BALL_ROW_START = (1.8, 2.4)  # m: the first ball's lane x when there are several (the one ball's: cross_x)
SPEED_WINDOW = 15  # control steps (0.3 s) over which the robot's forward speed is averaged for the release
BAR_HALF = (0.1, 0.5, 0.15)
BAR_AMPLITUDE = 2.0  # m: the bar's centre sweeps this far to either side of the path
BAR_PERIOD = (5.0, 7.0)  # s per back-and-forth sweep, drawn per episode
BAR_MOTIONS = ("sliding", "released")
DEFAULT_BAR_MOTION = "released"  # the CLIs' default since the thirty-eighth session (2026-12-20)
BAR_MOTION = DEFAULT_BAR_MOTION  # as built in this process: `set_bar(motion=...)`
BAR_REST = 1.2  # m: the released bar's centre rests this far left of the path line, and as far right once crossed
BAR_RELEASE_STREAM = 77  # the released bar's release time: rng([seed, 77]), every other draw the sliding bar's
BAR_KINDS = ("sliding_bar", "released_bar")  # the layouts' kind of a bar, by its motion


def set_bar(
    amplitude: float | None = None, period: tuple[float, float] | None = None, motion: str | None = None
) -> None:
    """Change the bar of every go_avoid built from now on in this process: the sliding bar's
    sweep (a design sweep: scripts/lagged_expert.py, scripts/bar_waits.py) or the bar's motion
    (`BAR_MOTIONS`: collection and evaluation, `--go-avoid-bar`); None keeps a constant as it is."""
    global BAR_AMPLITUDE, BAR_PERIOD, BAR_MOTION
    if motion is not None:
        if motion not in BAR_MOTIONS:
            raise ValueError(f"the bar's motion must be one of {BAR_MOTIONS}, got {motion!r}")
        BAR_MOTION = motion
    if amplitude is not None:
        if not amplitude > 0:
            raise ValueError(f"the bar's amplitude must be > 0 m, got {amplitude}")
        BAR_AMPLITUDE = float(amplitude)
    if period is not None:
        lo, hi = (float(v) for v in period)
        if not 0 < lo <= hi:
            raise ValueError(f"the bar's period range needs 0 < lo <= hi, got {tuple(period)}")
        BAR_PERIOD = (lo, hi)


def ball_count_arg(text: str) -> int:
    """argparse type of `--go-avoid-balls`: an integer >= 1, else a clear usage error."""
    try:
        count = int(text)
    except ValueError:
        count = 0
    if count < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
    return count


def add_go_avoid_arguments(parser: argparse.ArgumentParser) -> None:
    """The `--go-avoid-balls K` and `--go-avoid-bar MOTION` options that collection, evaluation
    and the sweep share (`configure` applies them)."""
    parser.add_argument(
        "--go-avoid-balls",
        type=ball_count_arg,
        default=DEFAULT_BALL_COUNT,
        help=f"go_avoid: balls beside the path, one rolls (default {DEFAULT_BALL_COUNT})",
    )
    parser.add_argument(
        "--go-avoid-bar",
        choices=BAR_MOTIONS,
        default=DEFAULT_BAR_MOTION,
        help=f"go_avoid: the bar slides back and forth or is released as the ball is (default {DEFAULT_BAR_MOTION})",
    )


@contextmanager
def bar_motion(motion: str) -> Iterator[None]:
    """Build go_avoid with this bar motion inside the block, as before after it (a script reading
    data of one motion, whatever the process's)."""
    before = BAR_MOTION
    set_bar(motion=motion)
    try:
        yield
    finally:
        set_bar(motion=before)


def configure(balls: int = DEFAULT_BALL_COUNT, bar: str = DEFAULT_BAR_MOTION) -> dict[str, int | str]:
    """Set go_avoid's scene for this process (and for each worker: their inits call it); returns
    what a dataset or result records of it."""
    set_ball_release(count=balls)
    set_bar(motion=bar)
    return {"go_avoid_balls": BALL_COUNT, "go_avoid_bar": BAR_MOTION}


def set_ball_release(time_range: tuple[float, float] | None = None, count: int | None = None) -> None:
    """Change the ball's release time range (`BALL_RELEASE_TIME`, s) or the number of balls
    (`BALL_COUNT`) of every go_avoid built from now on in this process, as `set_bar` does for
    the bar; None keeps it as it is.

    Why several balls (the default since the thirtieth session, BENCHMARKS.md "Anticipated balls"): with one ball
    a robot at cruise speed is always released 0.8-1.0 m before its lane, so a planner can
    stop there on a frame taken before the roll, and both learned planners mostly do. With a
    row of look-alike balls of which a drawn one rolls, where the roll comes is not in the
    frame; only seeing it roll tells."""
    global BALL_RELEASE_TIME, BALL_COUNT
    if count is not None:
        if int(count) != count or count < 1:
            raise ValueError(f"the ball count must be an integer >= 1, got {count}")
        BALL_COUNT = int(count)
    if time_range is not None:
        lo, hi = (float(v) for v in time_range)
        if not 0 < lo <= hi:
            raise ValueError(f"the ball's release time range needs 0 < lo <= hi, got {tuple(time_range)}")
        BALL_RELEASE_TIME = (lo, hi)


def bar_y(layout: dict, t: float | np.ndarray) -> float | np.ndarray:
    """The sliding bar's centre y at simulated time(s) `t` of a go_avoid layout."""
    w = 2 * np.pi / layout["bar_period"]
    return layout["obstacle_pos"][1] + layout["bar_amplitude"] * np.sin(w * np.asarray(t) + layout["bar_phase"])


class GoAvoid(Task):
    name = "go_avoid"
    time_limit_s = 20.0

    def _generate(self, rng):
        color = str(rng.choice(colors_for(self.split)))
        shape = str(rng.choice(shapes_for(self.split)))
        tx, ty = float(rng.uniform(4.5, 5.5)), float(rng.uniform(-0.5, 0.5))
        kind = OBSTACLE_KINDS[int(rng.integers(3))]
        cross_x = float(rng.uniform(2.0, 3.0))
        line_y = ty * cross_x / tx
        lay = {"target": {"color": color, "shape": shape, "pos": (tx, ty)}, "kind": kind, "cross_x": cross_x}
        if kind == "static":
            lay["obstacle_pos"] = (cross_x, line_y + float(rng.uniform(-0.15, 0.15)))
        elif kind == "rolling_ball":
            offset = float(rng.uniform(*BALL_OFFSET))
            release_time = float(rng.uniform(*BALL_RELEASE_TIME))
            if BALL_COUNT > 1:  # drawn after the one ball's draws: with one ball every episode is as before
                live = int(rng.integers(BALL_COUNT))
                row0 = float(rng.uniform(*BALL_ROW_START))
                lanes = [row0 + j * BALL_SPACING for j in range(BALL_COUNT)]
                offsets = [float(rng.uniform(*BALL_OFFSET)) for _ in lanes]
                offsets[live] = offset
                cross_x, line_y = lanes[live], ty * lanes[live] / tx
                lay["cross_x"] = cross_x
                lay["resting_balls"] = [
                    (x, ty * x / tx + o) for j, (x, o) in enumerate(zip(lanes, offsets, strict=True)) if j != live
                ]
                lay["live_ball"] = live
            lay["obstacle_pos"] = (cross_x, line_y + offset)
            lay["ball_vel"] = (0.0, -offset / release_time)
            lay["release_time"] = release_time
        else:  # drawn alike for both motions: the rest of the episode (target, instruction) is the same
            period, phase = float(rng.uniform(*BAR_PERIOD)), float(rng.uniform(0, 2 * np.pi))
            lay["obstacle_pos"] = (cross_x, line_y)
            if BAR_MOTION == "sliding":
                lay.update(bar_amplitude=BAR_AMPLITUDE, bar_period=period, bar_phase=phase)
            else:
                release = np.random.default_rng([self.seed, BAR_RELEASE_STREAM]).uniform(*BALL_RELEASE_TIME)
                lay.update(kind="released_bar", bar_rest=BAR_REST, release_time=float(release))
        self.layout.update(lay)
        return {"object": f"{color} {shape}"}

    def _add_objects(self, spec):
        t = self.layout["target"]
        add_shape(spec, "target", t["shape"], t["color"], t["pos"])
        ox, oy = self.layout["obstacle_pos"]
        grey = [0.45, 0.45, 0.45, 1]
        kind = self.layout["kind"]
        if kind == "static":
            body = spec.worldbody.add_body(name="obstacle", pos=[ox, oy, 0.25])
            body.add_geom(name="obstacle_block", type=GEOM.mjGEOM_BOX, size=[0.25, 0.25, 0.25], rgba=grey, **OBJ)
        elif kind == "rolling_ball":
            ball = {"type": GEOM.mjGEOM_SPHERE, "size": [BALL_RADIUS, 0, 0], "rgba": [0.3, 0.3, 0.35, 1], **OBJ}
            body = spec.worldbody.add_body(name="obstacle", pos=[ox, oy, BALL_RADIUS])
            body.add_freejoint(name="obstacle_free")
            body.add_geom(name="obstacle_ball", mass=2.0, **ball)
            for j, (rx, ry) in enumerate(self.layout.get("resting_balls", [])):  # look alike, never roll
                rest = spec.worldbody.add_body(name=f"obstacle_rest{j}", pos=[rx, ry, BALL_RADIUS])
                rest.add_geom(name=f"obstacle_rest{j}_ball", **ball)
        else:  # the released bar starts at rest beside the path, in the first frame too
            oy += self.layout.get("bar_rest", 0.0)
            body = spec.worldbody.add_body(name="obstacle", pos=[ox, oy, BAR_HALF[2]], mocap=True)
            body.add_geom(
                name="obstacle_bar", type=GEOM.mjGEOM_BOX, size=list(BAR_HALF), rgba=[0.35, 0.3, 0.3, 1], **OBJ
            )

    def _after_build(self):
        m, d = self.world.model, self.world.data
        self.obstacle_geoms = geom_ids(m, "obstacle")
        self.obstacle_body = m.body("obstacle").id
        if self.layout["kind"] == "rolling_ball":
            adr = m.jnt_dofadr[m.joint("obstacle_free").id]
            vy = self.layout["ball_vel"][1]
            self._ball_dof = adr
            self._ball_init_vel = np.array([0.0, vy, 0.0, -vy / BALL_RADIUS, 0.0, 0.0])
        self._mocap_id = m.body_mocapid[self.obstacle_body]
        self._ball_released = False  # every reset builds a fresh world: the ball rests again
        self.ball_release_x: float | None = None  # the robot's base x when the ball started rolling
        self.bar_release_t: float | None = None  # the simulated time the released bar started moving
        self._recent_x: deque[float] = deque(maxlen=SPEED_WINDOW + 1)
        del d

    def _release_due(self) -> float | None:
        """The robot's base x if, at its speed, it would reach the meeting point within the drawn
        `release_time` (the ball's and the released bar's rule), else None."""
        x = float(self.robot_xy_yaw()[0][0])
        self._recent_x.append(x)
        speed = max(0.0, (x - self._recent_x[0]) / (LC.CONTROL_DT * max(1, len(self._recent_x) - 1)))
        to_meet = self.layout["cross_x"] - BALL_MEET_SHORT - x
        return x if to_meet <= speed * self.layout["release_time"] else None

    def _before_step(self):
        d = self.world.data
        kind = self.layout["kind"]
        if kind == "rolling_ball" and not self._ball_released:
            x = self._release_due()
            if x is not None:
                d.qvel[self._ball_dof : self._ball_dof + 6] = self._ball_init_vel  # rolling without slipping
                self._ball_released = True
                self.ball_release_x = x
        if kind == "released_bar" and self.bar_release_t is None and self._release_due() is not None:
            self.bar_release_t = self.world.time
        if kind in BAR_KINDS:
            d.mocap_pos[self._mocap_id] = self._bar_pos(self.world.time)

    def _bar_pos(self, t: float) -> np.ndarray:
        """The bar's centre at simulated time `t` (a released bar not yet released stays at rest:
        the expert, which reads it ahead, cannot foresee the release either)."""
        lay = self.layout
        if lay["kind"] == "sliding_bar":
            y = bar_y(lay, t)
        else:
            t0, rest, crossing = self.bar_release_t, lay["bar_rest"], lay["release_time"]
            moved = 0.0 if t0 is None or t <= t0 else min(t - t0, 2 * crossing) * rest / crossing
            y = lay["obstacle_pos"][1] + rest - moved
        return np.array([lay["obstacle_pos"][0], y, BAR_HALF[2]])

    def referent_xy(self) -> np.ndarray:
        return np.array(self.layout["target"]["pos"], dtype=float)

    def variant(self) -> str:
        return self.layout["kind"]

    def _evaluate(self):
        if touching(self.world.data, self.robot_geoms, self.obstacle_geoms):
            return False, "collision"
        xy, _ = self.robot_xy_yaw()
        return bool(np.linalg.norm(xy - np.array(self.layout["target"]["pos"])) < SUCCESS_RADIUS), None

    def obstacle_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Obstacle (position xy, velocity xy) now."""
        kind = self.layout["kind"]
        if kind in BAR_KINDS:
            t = self.world.time
            p = self._bar_pos(t)
            v = (self._bar_pos(t + 1e-3) - p) / 1e-3
            return p[:2], v[:2]
        pos = self.world.data.xpos[self.obstacle_body][:2].copy()
        if kind == "rolling_ball":
            vel = self.world.data.qvel[self._ball_dof : self._ball_dof + 2].copy()
            return pos, vel
        return pos, np.zeros(2)

    def _task_privileged(self):
        pos, vel = self.obstacle_state()
        bar_radius = float(np.hypot(*BAR_HALF[:2]))
        radius = {"static": 0.36, "rolling_ball": BALL_RADIUS, "sliding_bar": bar_radius, "released_bar": bar_radius}
        out = {
            "target_xy": np.array(self.layout["target"]["pos"]),
            "obstacles": [],
            "moving": [],
            "kind": self.layout["kind"],
        }
        if self.layout["kind"] == "static":
            out["obstacles"].append(pos)
        else:
            out["moving"].append(
                {
                    "pos": pos,
                    "vel": vel,
                    "radius": radius[self.layout["kind"]],
                    "half_extent": np.array(BAR_HALF[:2])
                    if self.layout["kind"] in BAR_KINDS
                    else np.array([BALL_RADIUS, BALL_RADIUS]),
                }
            )
        return out
