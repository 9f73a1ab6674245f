"""Task suite: deterministic builds, success/failure detectors on scripted situations, experts."""

import mujoco
import numpy as np
import pytest

from locomotion import commands as cmds
from locomotion.policy import SHIPPED_WALKER, load_walker
from tasks import SPLITS, TASKS, make_task
from tasks.go_avoid import BALL_MEET_SHORT, BALL_RELEASE_TIME, SPEED_WINDOW
from tasks.loop import ExpertPlanner, run_episode
from tasks.vocab import instruction_templates

needs_walker = pytest.mark.skipif(not SHIPPED_WALKER.is_file(), reason="no shipped walker yet")


@pytest.fixture(scope="module")
def walker():
    if SHIPPED_WALKER.is_file():
        return load_walker()
    from locomotion.policy import WalkerPolicy

    return WalkerPolicy()  # untrained, only for scene tests


def teleport(task, x, y, yaw=0.0, z=None):
    d = task.world.data
    d.qpos[0:2] = [x, y]
    if z is not None:
        d.qpos[2] = z
    d.qpos[3:7] = [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]
    d.qvel[:] = 0
    mujoco.mj_forward(task.world.model, d)


@pytest.mark.parametrize("name", sorted(TASKS))
def test_builds_and_resets_deterministically(name, walker):
    a = make_task(name, "seen", seed=3, walker=walker)
    b = make_task(name, "seen", seed=3, walker=walker)
    oa, ob = a.reset(), b.reset()
    assert a.instruction == b.instruction and a.layout == b.layout
    np.testing.assert_array_equal(oa["image"], ob["image"])
    assert oa["image"].shape == (64, 64, 3)
    c = make_task(name, "seen", seed=4, walker=walker)
    c.reset()
    assert c.layout != a.layout


@pytest.mark.parametrize("name", sorted(TASKS))
def test_generate_matches_reset_without_building(name, walker):
    """`generate` draws reset's layout and instruction cheaply; `referent_xy` is the named object."""
    a = make_task(name, "seen", seed=7, walker=walker)
    a.generate()
    assert a.world is None  # no scene was compiled
    b = make_task(name, "seen", seed=7, walker=walker)
    b.reset()
    assert a.layout == b.layout and a.instruction == b.instruction
    np.testing.assert_array_equal(a.referent_xy(), b.referent_xy())
    target = b.privileged().get("gate_xy", b.privileged()["target_xy"])
    if name != "crawl":  # crawl's goal lies beyond its referent, the bar
        np.testing.assert_allclose(b.referent_xy(), target)


def test_splits_use_their_vocabulary(walker):
    seen = make_task("go_to", "seen", seed=0, walker=walker)
    seen.reset()
    unseen = make_task("go_to", "unseen_visual", seed=0, walker=walker)
    unseen.reset()
    assert {o["color"] for o in seen.layout["objects"]} <= {"blue", "green", "red", "yellow"}
    assert {o["color"] for o in unseen.layout["objects"]} <= {"gold", "orange", "pink", "purple"}
    lang = make_task("go_to", "unseen_language", seed=0, walker=walker)
    lang.reset()
    templates = instruction_templates()["tasks"]["go_to"]
    assert any(lang.instruction.startswith(t.split("{")[0]) for t in templates["unseen_language"])


def test_user_instruction_is_used(walker):
    task = make_task("crawl", "seen", seed=0, walker=walker, instruction="please crawl, little robot")
    assert task.reset()["instruction"] == "please crawl, little robot"


def test_bad_names_are_clear_errors():
    with pytest.raises(ValueError, match="unknown task"):
        make_task("fly")
    with pytest.raises(ValueError, match="unknown split"):
        make_task("go_to", split="unseen")
    assert set(SPLITS) == {"seen", "unseen_visual", "unseen_language"}


def test_reaching_is_success(walker):
    task = make_task("go_to", seed=1, walker=walker)
    task.reset()
    tx, ty = task.target_xy()
    teleport(task, tx - 0.8, ty)
    _, info = task.step(cmds.make_command("trot"))
    assert info.success


def test_touching_the_bar_fails(walker):
    task = make_task("crawl", seed=1, walker=walker)
    task.reset()
    teleport(task, task.layout["bar_x"], task.layout["bar_y"], z=0.32)
    _, info = task.step(cmds.make_command("trot"))
    assert info.failure == "touched_bar"


def test_ball_in_and_out_of_the_tray(walker):
    task = make_task("unload", seed=1, walker=walker)
    task.reset()
    d, m = task.world.data, task.world.model
    adr = task._ball_qpos
    tx, ty = task.tray_xy()
    d.qpos[adr : adr + 3] = [tx, ty, 0.04]
    d.qvel[task._ball_dof : task._ball_dof + 6] = 0
    mujoco.mj_forward(m, d)
    info = None
    for _ in range(10):
        _, info = task.step(cmds.make_command("trot"))
        if info.done:
            break
    assert info.success
    task.reset()
    d, m = task.world.data, task.world.model  # reset builds a fresh world
    d.qpos[adr : adr + 3] = [1.0, -2.0, 0.03]
    mujoco.mj_forward(m, d)
    _, info = task.step(cmds.make_command("trot"))
    assert info.failure == "ball_dropped"


def test_falling_fails(walker):
    task = make_task("go_to", seed=1, walker=walker)
    task.reset()
    d = task.world.data
    d.qpos[3:7] = [0.0, 1.0, 0.0, 0.0]  # upside down
    d.qpos[2] = 0.15
    mujoco.mj_forward(task.world.model, d)
    _, info = task.step(cmds.make_command("trot"))
    assert info.failure == "fell"


def test_walking_upright_into_a_distractor_is_a_collision_not_a_fall(walker):
    """The walker's fall test counts any trunk contact; an upright robot pressed against an
    object of the scene collided with it (go_to's wrong-target walks ended as "fell")."""
    task = make_task("go_to", seed=1, walker=walker, render=False)
    task.reset()
    lay = task.layout
    distractor = next(o for i, o in enumerate(lay["objects"]) if i != lay["target"])
    d = task.world.data
    d.qpos[0:2] = [distractor["pos"][0] - 0.45, distractor["pos"][1]]  # facing it (yaw 0), 0.45 m short
    d.qpos[3:7] = [1.0, 0.0, 0.0, 0.0]
    mujoco.mj_forward(task.world.model, d)
    for _ in range(100):
        _, info = task.step(cmds.make_command("trot", vx=0.5))
        if info.done:
            break
    state = task.world.state()
    assert info.failure == "collision"
    assert state.fallen and not state.tipped


def test_rolling_ball_waits_in_view_until_the_robot_comes_near(walker):
    task = make_task("go_avoid", "seen", seed=100001, walker=walker, render=False)
    task.reset()
    assert task.variant() == "rolling_ball"
    lay = task.layout
    for _ in range(5):
        task.step(cmds.make_command("trot"))
    pos, vel = task.obstacle_state()
    assert np.abs(vel).max() < 1e-3  # at rest while the robot is far
    xy, _ = task.robot_xy_yaw()
    left = pos[1] - lay["target"]["pos"][1] * pos[0] / lay["target"]["pos"][0]
    assert 0.45 < left < 0.65  # beside the path, on the left
    assert np.degrees(np.arctan2(pos[1] - xy[1], pos[0] - xy[0])) < 75.0 / 2  # in the head camera's view
    assert task.ball_release_x is None
    teleport(task, lay["cross_x"] - BALL_MEET_SHORT + 0.05, xy[1])  # at the meeting point: due at once
    for _ in range(3):
        task.step(cmds.make_command("trot"))
    _, vel = task.obstacle_state()
    assert vel[1] < -0.2  # released: rolling across the path, to the right


@needs_walker
def test_rolling_ball_waits_for_a_slow_robot_to_come_nearer(walker):
    """Released on time to reach, not distance: creeping towards the ball buys no time to react,
    and the ball meets the robot wherever its speed brings it."""

    def release_distance(vx: float) -> float:
        task = make_task("go_avoid", "seen", seed=100001, walker=walker, render=False)
        task.reset()
        while task.ball_release_x is None and task.world.time < 12.0:
            task.step(cmds.make_command("trot", vx=vx))
        assert task.ball_release_x is not None
        return task.layout["cross_x"] - task.ball_release_x

    fast, slow = release_distance(0.7), release_distance(0.3)
    assert slow < fast - 0.15
    assert BALL_MEET_SHORT < slow and fast < BALL_MEET_SHORT + 0.7 * BALL_RELEASE_TIME[1] + 0.05


@needs_walker
def test_rolling_ball_hits_a_robot_that_walks_on(walker, monkeypatch):
    from tasks import experts

    class WalkOn(experts.GoAvoidExpert):
        def crossing_clear(self, *args) -> bool:
            return True

    seed = 100001
    expert = run_episode(make_task("go_avoid", "seen", seed=seed, walker=walker, render=False), ExpertPlanner(), seed)
    monkeypatch.setitem(experts.EXPERTS, "go_avoid", WalkOn)
    blind = run_episode(make_task("go_avoid", "seen", seed=seed, walker=walker, render=False), ExpertPlanner(), seed)
    assert expert.success and blind.failure == "collision"


def _released_bar_seed(monkeypatch) -> int:
    """go_avoid built with the released bar from now on (restored after the test); a seed that draws a bar."""
    import tasks.go_avoid as go_avoid

    monkeypatch.setattr(go_avoid, "BAR_MOTION", "sliding")  # restored after the test
    for seed in range(100000, 100040):
        task = make_task("go_avoid", "seen", seed, render=False)
        task.generate(seed)
        if task.layout["kind"] == "sliding_bar":
            sliding = dict(task.layout)
            break
    else:
        raise AssertionError("no bar in 40 seeds")
    with pytest.raises(ValueError, match="motion"):
        go_avoid.set_bar(motion="wobbly")
    go_avoid.set_bar(motion="released")
    task.generate(seed)
    assert task.layout["kind"] == "released_bar"
    for key in ("target", "cross_x", "obstacle_pos"):  # the rest of the episode is the sliding bar's
        assert task.layout[key] == sliding[key]
    assert BALL_RELEASE_TIME[0] <= task.layout["release_time"] <= BALL_RELEASE_TIME[1]
    return seed


@needs_walker
def test_released_bar_rests_beside_the_path_until_due_then_crosses_once(walker, monkeypatch):
    """The released bar rests BAR_REST left of the path (in the first frame too), is released by
    the ball's rule, reaches the path line release_time later and rests as far on the right."""
    from tasks.go_avoid import BAR_REST

    seed = _released_bar_seed(monkeypatch)
    task = make_task("go_avoid", "seen", seed=seed, walker=walker, render=False)
    task.reset()
    lay = task.layout
    line_y = lay["obstacle_pos"][1]
    assert task.body_pos("obstacle")[1] - line_y == pytest.approx(BAR_REST)  # before any step
    for _ in range(5):
        task.step(cmds.make_command("trot"))
    pos, vel = task.obstacle_state()
    assert pos[1] - line_y == pytest.approx(BAR_REST) and np.abs(vel).max() < 1e-6
    assert task.bar_release_t is None
    xy, _ = task.robot_xy_yaw()
    teleport(task, lay["cross_x"] - BALL_MEET_SHORT - 0.05, xy[1])  # at cruise speed: due at once
    for _ in range(SPEED_WINDOW + 2):
        task.step(cmds.make_command("trot"))
        if task.bar_release_t is not None:
            break
    t0, crossing = task.bar_release_t, lay["release_time"]
    assert t0 is not None and task.obstacle_state()[1][1] == pytest.approx(-BAR_REST / crossing)
    assert task._bar_pos(t0 + crossing)[1] == pytest.approx(line_y)
    for t in (t0 + 2 * crossing, t0 + 10.0):
        assert task._bar_pos(t)[1] == pytest.approx(line_y - BAR_REST)


@needs_walker
def test_released_bar_stops_the_expert_and_hits_a_robot_that_walks_on(walker, monkeypatch):
    from tasks import experts

    class WalkOn(experts.GoAvoidExpert):
        def crossing_clear(self, *args) -> bool:
            return True

    seed = _released_bar_seed(monkeypatch)
    expert = run_episode(make_task("go_avoid", "seen", seed=seed, walker=walker, render=False), ExpertPlanner(), seed)
    monkeypatch.setitem(experts.EXPERTS, "go_avoid", WalkOn)
    blind = run_episode(make_task("go_avoid", "seen", seed=seed, walker=walker, render=False), ExpertPlanner(), seed)
    assert expert.success and blind.failure == "collision"


def test_rolling_ball_release_time_is_drawn_on_its_own():
    # the release time is drawn per episode, on its own (not from the ball's rest spot or speed)
    lays = []
    for seed in range(100000, 100040):
        task = make_task("go_avoid", "seen", seed, render=False)
        task.generate(seed)
        if task.layout["kind"] == "rolling_ball":
            lays.append(task.layout)
    times = [lay["release_time"] for lay in lays]
    assert len(lays) >= 5 and max(times) - min(times) > 0.1
    assert all(BALL_RELEASE_TIME[0] <= t <= BALL_RELEASE_TIME[1] for t in times)


def test_sliding_bar_sweeps_as_its_constants_say(monkeypatch):
    """set_bar (BAR_AMPLITUDE, BAR_PERIOD) sets the bar: scripts/lagged_expert.py sweeps it."""
    import tasks.go_avoid as go_avoid

    monkeypatch.setattr(go_avoid, "BAR_AMPLITUDE", go_avoid.BAR_AMPLITUDE)  # restored after the test
    monkeypatch.setattr(go_avoid, "BAR_PERIOD", go_avoid.BAR_PERIOD)
    monkeypatch.setattr(go_avoid, "BAR_MOTION", "sliding")
    with pytest.raises(ValueError, match="amplitude"):
        go_avoid.set_bar(amplitude=0.0)
    with pytest.raises(ValueError, match="period"):
        go_avoid.set_bar(period=(9.0, 7.0))
    go_avoid.set_bar(1.2, (8.0, 8.0))
    for seed in range(100000, 100040):
        task = make_task("go_avoid", "seen", seed, render=False)
        task.generate(seed)
        if task.layout["kind"] == "sliding_bar":
            break
    else:
        raise AssertionError("no sliding bar in 40 seeds")
    assert task.layout["bar_amplitude"] == 1.2 and task.layout["bar_period"] == 8.0
    line_y = task.layout["obstacle_pos"][1]
    ys = np.array([task._bar_pos(t)[1] - line_y for t in np.linspace(0.0, 8.0, 401)])
    assert abs(ys).max() == pytest.approx(1.2, abs=1e-3)
    assert task._bar_pos(3.0)[1] == pytest.approx(task._bar_pos(11.0)[1])  # one period later, the same place
    ts = np.linspace(0.0, 8.0, 17)  # bar_y, vectorised (scripts/bar_waits.py), is the scene's bar
    assert go_avoid.bar_y(task.layout, ts) == pytest.approx([task._bar_pos(t)[1] for t in ts])


def test_ball_release_time_is_set_and_checked(monkeypatch):
    """set_ball_release fixes the ball's release time (scripts/lagged_expert.py --release-time)."""
    import tasks.go_avoid as go_avoid

    monkeypatch.setattr(go_avoid, "BALL_RELEASE_TIME", go_avoid.BALL_RELEASE_TIME)  # restored after the test
    for bad in ((0.0, 0.5), (0.9, 0.7)):
        with pytest.raises(ValueError, match="release time"):
            go_avoid.set_ball_release(bad)
    go_avoid.set_ball_release((0.6, 0.6))
    times = []
    for seed in range(100000, 100040):
        task = make_task("go_avoid", "seen", seed, render=False)
        task.generate(seed)
        lay = task.layout
        if lay["kind"] == "rolling_ball":
            times.append(lay["release_time"])
            (tx, ty), ball_y = lay["target"]["pos"], lay["obstacle_pos"][1]
            # the ball crosses from rest to the robot's line (y = ty x / tx) in that time
            assert lay["ball_vel"][1] * 0.6 == pytest.approx(lay["cross_x"] * ty / tx - ball_y)
    assert len(times) >= 3 and all(t == 0.6 for t in times)


@needs_walker
def test_rolling_ball_punishes_a_late_answer(walker):
    """The expert itself, behind quart's latency under fuyu-8b (0.5 s, one command per answer),
    runs into the ball; behind quart-online-10's (0.2 s, ten commands per answer) it stops in time."""
    from tasks.latency import make_latency

    seed, fuyu = 100001, make_latency("fuyu-8b")

    def run(tokens: int, chunk: int):
        task = make_task("go_avoid", "seen", seed, walker=walker, render=False)
        return run_episode(task, ExpertPlanner(tokens_per_query=tokens, chunk=chunk), seed, fuyu)

    late, quick = run(12, 1), run(4, 10)
    assert late.failure == "collision" and quick.success
    assert late.queries < quick.queries  # 2 Hz against 5 Hz answers


def test_a_late_expert_catches_up_on_the_steps_it_skipped(walker):
    """Behind a planner's latency the expert answers every few steps; its command low-pass
    then advances as many 50 Hz steps as passed (one answer 0.5 s late is not 25 times slower
    to brake than the per-step expert), and one step per answer when queried every step."""
    from tasks import experts

    class Switch(experts.Expert):
        vx = 0.7

        def plan(self, task, priv):
            return self.vx, 0.0, 0.0, {}

    task = make_task("go_to", "seen", seed=3, walker=walker, render=False)
    task.reset()
    stepwise, caught_up = Switch(), Switch()
    stepwise.act(task), caught_up.act(task)
    stepwise.vx = caught_up.vx = 0.0
    for _ in range(5):
        a = stepwise.act(task)
    b = caught_up.act(task, steps=5)
    np.testing.assert_allclose(a, b, atol=1e-9)
    assert b[cmds.IDX["vx"]] == pytest.approx(0.7 * 0.75**5)

    planner = ExpertPlanner(tokens_per_query=12)
    planner.reset(task)
    planner.expert = Switch()
    planner.act(None, task)
    planner.expert.vx = 0.0
    for _ in range(25):
        task.step(cmds.make_command("trot", vx=0.0))
    commands, _ = planner.act(None, task)  # 25 steps later: nearly stopped, not 0.75 of the way
    assert commands[0, cmds.IDX["vx"]] == pytest.approx(0.7 * 0.75**25, abs=1e-6)


@needs_walker
@pytest.mark.parametrize("name", sorted(TASKS))
def test_expert_solves_each_task(name, walker):
    solved = 0
    for seed in (11, 12):
        task = make_task(name, "seen", seed=seed, walker=walker, render=False)
        solved += run_episode(task, ExpertPlanner(), seed).success
    assert solved >= 1, f"expert failed {name} on both seeds"


def test_gymnasium_registration(walker):
    import gymnasium as gym

    from tasks.gym_envs import GYM_IDS

    assert set(GYM_IDS) == set(TASKS)
    env = gym.make(GYM_IDS["go_through"], split="unseen_visual", seed=2, walker=walker)
    obs, info = env.reset(seed=2)
    assert obs["image"].shape == (64, 64, 3) and "gate" in info["instruction"]
    obs, reward, term, trunc, info = env.step(cmds.make_command("trot"))
    assert obs["proprio"].shape == (23,) and reward == 0.0 and not term


@needs_walker
def test_lagged_expert_script_takes_more_answer_shapes(capsys):
    """scripts/lagged_expert.py --shape NAME=TxN adds an answer shape; a malformed one is an error."""
    import importlib.util
    import json
    from pathlib import Path

    path = Path(__file__).parents[1] / "scripts/lagged_expert.py"
    spec = importlib.util.spec_from_file_location("lagged_expert", path)
    lagged = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(lagged)
    for bad in ("two=2", "=2x10", "two=2x0"):
        with pytest.raises(SystemExit, match="shape"):
            lagged.main(["--shape", bad])
    lagged.main(["--tasks", "go_to", "--episodes", "1", "--workers", "1", "--shape", "two=2x10", "--json"])
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["shapes"]["two"] == {"tokens": 2, "commands": 10}
    assert set(out) >= {"quart", "quart-online-10", "none", "two"}
    assert all(0.0 <= out[s]["go_to"]["success"] <= 1.0 for s in out["shapes"])


def test_ball_approach_tells_an_anticipated_stop_from_a_reaction():
    """scripts/ball_approach.py: the first stop near the ball is traced to the frame its answer
    was computed on, before the ball's release (anticipation) or after it (a reaction)."""
    import importlib.util
    from pathlib import Path
    from types import SimpleNamespace

    path = Path(__file__).parents[1] / "scripts/ball_approach.py"
    spec = importlib.util.spec_from_file_location("ball_approach", path)
    approach = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(approach)
    starts = [0.02 * i for i in range(100)]
    x = np.linspace(0.0, 2.0, 100)  # the lane at 2.1 m: within 2.2 m of it from the start

    def episode(stop_from: int, queries: list[float], arrivals: list[float]):
        vx = np.where(np.arange(100) >= stop_from, 0.0, 0.7)
        vx[:10] = 0.0  # standing until the first answer: not a stop for the ball
        record = {"position": np.stack([x, 0 * x, 0 * x], 1), "commands": np.stack([vx] + [0 * vx] * 11, 1)}
        return SimpleNamespace(record=record, query_times=queries, arrival_times=arrivals)

    # answers every 0.5 s, each computed on the frame 0.5 s before it arrives; the ball rolls at 0.9 s
    queries, arrivals = [0.0, 0.5, 1.0, 1.5], [0.5, 1.0, 1.5, 2.0]
    kind, detail = approach.first_stop(episode(50, queries, arrivals), 2.1, starts, 0.9)
    assert kind == "stopped on a frame before the release" and "-0.40 s" in detail  # arrived 1.0 s, frame 0.5 s
    kind, detail = approach.first_stop(episode(75, queries, arrivals), 2.1, starts, 0.9)
    assert kind == "stopped on a frame after it" and "+0.10 s" in detail  # arrived 1.5 s, frame 1.0 s
    assert approach.first_stop(episode(100, queries, arrivals), 2.1, starts, 0.9)[0] == "never stopped"
    assert approach.first_stop(episode(50, queries, arrivals), 2.1, starts, None)[0] == "stopped, never released"
    # a row of balls at 2.1, 2.8 and 3.5 m: one stop (at 1.0 m) counts for the first ball ahead within 2.2 m
    assert approach.stops_before_balls(episode(50, queries, arrivals), [2.1, 2.8, 3.5]) == [0]
    assert approach.stops_before_balls(episode(50, queries, arrivals), [3.5, 4.0]) == []  # 2.5 m ahead: too far
    assert approach.stops_before_balls(episode(100, queries, arrivals), [2.1]) == []  # the stand is not a stop
    assert approach.ball_lanes({"cross_x": 2.8, "resting_balls": [(3.5, 0.1), (2.1, 0.0)]}) == [2.1, 2.8, 3.5]


def test_a_row_of_balls_rolls_one_drawn_per_episode(walker, monkeypatch):
    """set_ball_release(count=3): three look-alike balls beside the path, one drawn per episode
    rolls (where the roll comes is not in the frame); the one-ball episodes stay as they were."""
    import tasks.go_avoid as go_avoid

    def ball_layouts(n: int) -> list[dict]:
        out = []
        for seed in range(100000, 100000 + n):
            task = make_task("go_avoid", "seen", seed, render=False)
            task.generate(seed)
            if task.layout["kind"] == "rolling_ball":
                out.append(dict(task.layout))
        return out

    monkeypatch.setattr(go_avoid, "BALL_COUNT", go_avoid.BALL_COUNT)  # restored after the test
    with pytest.raises(ValueError, match="ball count"):
        go_avoid.set_ball_release(count=0)
    go_avoid.set_ball_release(count=1)
    one = ball_layouts(90)
    go_avoid.set_ball_release(count=3)
    row = ball_layouts(90)
    assert len(row) == len(one) >= 5
    for a, b in zip(one, row, strict=True):  # the same draws first: the same target, release time, offset
        assert a["target"] == b["target"] and a["release_time"] == b["release_time"] and "resting_balls" not in a
        assert len(b["resting_balls"]) == 2
        lanes = sorted([b["cross_x"], *(x for x, _ in b["resting_balls"])])
        assert np.diff(lanes) == pytest.approx([go_avoid.BALL_SPACING] * 2)
        assert lanes[b["live_ball"]] == pytest.approx(b["cross_x"])
    assert {b["live_ball"] for b in row} == {0, 1, 2}
    # in the scene: the resting balls touch nothing and stay put, the drawn one rolls as the one ball does
    task = make_task("go_avoid", "seen", 100001, walker=walker, render=False)
    task.reset()
    rest = [task.world.model.body(f"obstacle_rest{j}").id for j in range(2)]
    before = task.world.data.xpos[rest].copy()
    teleport(task, task.layout["cross_x"] - BALL_MEET_SHORT + 0.05, task.robot_xy_yaw()[0][1])
    for _ in range(3):
        task.step(cmds.make_command("trot"))
    assert task.obstacle_state()[1][1] < -0.2 and task.ball_release_x is not None
    assert np.allclose(task.world.data.xpos[rest], before)


def test_obstacle_view_finds_the_block_leaving_the_view_and_the_experts_stand_off(walker, load_script, monkeypatch):
    """scripts/obstacle_view.py: a point ahead of the head camera is in view, one behind is not;
    the expert passes a static block's last stretch with the block out of view and stands
    before the sliding bar at its stand-off, not at the lane."""
    import tasks.go_avoid as go_avoid

    monkeypatch.setattr(go_avoid, "BAR_MOTION", "sliding")  # the script's main sets it so too
    view = load_script("obstacle_view")
    from tasks.evaluate import build_planner

    task = make_task("go_avoid", "seen", seed=100000, walker=walker, render=False)
    task.reset()
    m, d = task.world.model, task.world.data
    cam = d.cam_xpos[m.camera("head_camera").id]
    assert view.in_view(m, d, np.array([[cam[0] + 1.0, cam[1], 0.1]]))
    assert not view.in_view(m, d, np.array([[cam[0] - 1.0, cam[1], 0.1]]))
    task.close()
    expert = build_planner("expert")
    static = view.episode(expert, "seen", 100000, "none", walker)
    bar = view.episode(expert, "seen", 100003, "none", walker)
    assert static["kind"] == "static" and static["success"]
    assert 0.5 < static["last_seen_before_m"] < 1.5 and static["blind_s"] > 0.3
    assert bar["kind"] == "sliding_bar" and bar["success"]
    assert bar["stands_before_lane_m"] and not bar["stood_near_lane"]
    assert view.stands(np.zeros(40), np.r_[np.zeros(5), np.full(10, 0.5), np.zeros(25)], 1.0) == [1.0]
