import json

import numpy as np
import pytest

from locomotion.policy import SHIPPED_WALKER
from tasks import make_task
from tasks.collect import collect
from tasks.dataset import ChunkDataset, load_manifest, write_episode

needs_walker = pytest.mark.skipif(not SHIPPED_WALKER.is_file(), reason="no shipped walker yet")


def go_avoid_obstacle(seed: int) -> str:
    """The obstacle kind of a seen go_avoid episode (layout only, no scene built)."""
    task = make_task("go_avoid", "seen", seed, render=False)
    task.generate()
    return task.layout["kind"]


def fake_episode(root, task, seed, steps=40, success=True, instruction=None):
    cmds = np.tile(np.arange(12, dtype=np.float32), (steps, 1)) + np.arange(steps, dtype=np.float32)[:, None]
    arrays = {
        "commands": cmds,
        "proprio": np.zeros((steps, 23), np.float32),
        "position": np.zeros((steps, 3), np.float32),
        "yaw": np.zeros(steps, np.float32),
        "images": np.full((steps // 5, 8, 8, 3), seed, np.uint8),
        "image_steps": np.arange(0, steps, 5, dtype=np.int32),
    }
    sub = "episodes" if success else "failed"
    path = root / sub / task / "seen" / f"{seed:06d}.npz"
    meta = {
        "task": task,
        "split": "seen",
        "seed": seed,
        "instruction": instruction or f"go {seed}",
        "success": success,
        "failure": None,
        "length": steps,
        "version": 1,
    }
    write_episode(path, arrays, meta)
    return path


def test_round_trip_and_chunks_of_any_length(tmp_path):
    fake_episode(tmp_path, "go_to", 1)
    fake_episode(tmp_path, "go_to", 2, success=False)
    for n in (1, 5, 10):
        ds = ChunkDataset(tmp_path, chunk_len=n)
        assert len(ds) == 8  # only the successful episode, one sample per frame
        s = ds[3]
        assert s["chunk"].shape == (n, 12) and s["image"].shape == (8, 8, 3)
        assert s["step"] == 15 and s["chunk"][0, 0] == 15 and s["instruction"] == "go 1"
    # past the end the chunk repeats the last command
    ds = ChunkDataset(tmp_path, chunk_len=10)
    last = ds[7]["chunk"]
    assert last[-1, 0] == 39 and last[-2, 0] == 39
    # images are views into the loaded episode, not copies
    assert np.shares_memory(ds[0]["image"], ds.episodes[0].images)


def test_manifest_recovers_unlisted_files_and_torn_lines(tmp_path):
    fake_episode(tmp_path, "crawl", 5)
    (tmp_path / "manifest.jsonl").write_text('{"task": "crawl", "spl')  # torn line
    entries = load_manifest(tmp_path)
    assert len(entries) == 1 and entries[0]["seed"] == 5


def test_missing_dataset_is_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="tasks.collect"):
        ChunkDataset(tmp_path / "nothing", chunk_len=5)


@needs_walker
def test_collection_resumes_without_duplicates(tmp_path):
    out = tmp_path / "ds"
    first = collect(out, ["go_to"], ["seen"], episodes=1, workers=1, image_every=10, progress=False)
    assert first["episodes"] == 1
    # simulate an interrupted run: a half-written temp file and a lost manifest line
    (out / "episodes" / "go_to" / "seen").mkdir(parents=True, exist_ok=True)
    (out / "episodes" / "go_to" / "seen" / "000001.npz.123.tmp").write_bytes(b"partial")
    second = collect(out, ["go_to"], ["seen"], episodes=2, workers=1, image_every=10, progress=False)
    assert second["episodes"] == 1 and second["skipped"] == 1
    lines = [json.loads(x) for x in (out / "manifest.jsonl").read_text().splitlines()]
    assert sorted(e["seed"] for e in lines) == [0, 1]


def test_extend_merges_a_second_root(tmp_path):
    for s in (1, 2):
        fake_episode(tmp_path / "a", "go_to", s)
    fake_episode(tmp_path / "b", "crawl", 7, steps=20)
    a, b = ChunkDataset(tmp_path / "a", chunk_len=3), ChunkDataset(tmp_path / "b", chunk_len=3)
    n_a = len(a)
    a.extend(b)
    assert len(a) == n_a + len(b) and len(a.episodes) == 3
    last = a[len(a) - 1]
    assert last["task"] == "crawl" and last["image"][0, 0, 0] == 7  # indexes into b's episode
    with pytest.raises(ValueError, match="chunk length"):
        a.extend(ChunkDataset(tmp_path / "b", chunk_len=4))


@needs_walker
def test_noisy_collection_records_clean_labels(tmp_path):
    """--noise: the robot executes label + correlated noise; the dataset's target is the clean label."""
    from locomotion import commands as C
    from tasks.experts import CommandNoise

    out = tmp_path / "ds"
    collect(out, ["go_to"], ["seen"], episodes=1, workers=1, image_every=10, progress=False, noise=2.0, seed_base=3)
    (entry,) = load_manifest(out)
    assert entry["noise"] == 2.0 and 0.0 < entry["noise_scale"] <= 2.0
    task = make_task("go_to", "seen", 3)
    task.generate()
    assert entry["referent_xy"] == pytest.approx(task.referent_xy().tolist())  # the named object, privileged
    with np.load(out / entry["path"]) as z:
        labels, executed, proprio = z["commands"], z["executed"], z["proprio"]
    vel = list(CommandNoise.DIMS)
    rest = [i for i in range(C.COMMAND_DIM) if i not in vel and i != C.IDX["terminate"]]
    assert np.abs(executed[:, vel] - labels[:, vel]).mean() > 0.01  # perturbed
    np.testing.assert_allclose(executed[:, rest], labels[:, rest], atol=1e-6)  # posture untouched
    np.testing.assert_allclose(proprio[1:, -C.COMMAND_DIM :], executed[:-1], atol=1e-6)  # planner sees executed
    # the same seed draws the same noise; scale 0 is the clean expert
    n1, n2 = CommandNoise(1.0, 5), CommandNoise(1.0, 5)
    cmd = C.make_command("trot", vx=0.5)
    assert np.array_equal(n1(cmd), n2(cmd)) and not np.array_equal(n1(cmd), cmd)
    assert np.array_equal(CommandNoise(0.0, 5)(cmd), cmd)


def test_hesitation_holds_the_first_walk_on_after_a_stop():
    """After >= MIN_STAND_S of a standing label, the first walk-on is executed as "stand" for the drawn time, once."""
    from locomotion import commands as C
    from tasks.experts import Hesitation

    dt, vx, vy = 0.02, C.IDX["vx"], C.IDX["vy"]
    walk, stand = C.make_command("trot", vx=0.6, vy=0.1, wz=0.3), C.make_command("trot", wz=0.3)
    schedule = [walk] * 20 + [stand] * 30 + [walk] * 200 + [stand] * 30 + [walk] * 200
    hes = Hesitation(3.0, seed=7)
    executed = np.array([hes(label, label.copy(), i * dt) for i, label in enumerate(schedule)])
    assert hes.count == 1 and 0.0 < hes.total_s <= 3.0
    held = np.flatnonzero((executed[:, vx] == 0) & (np.array(schedule)[:, vx] > 0))
    assert held[0] == 50 and np.all(np.diff(held) == 1)  # from the first walk-on, in one stretch
    assert len(held) == pytest.approx(hes.total_s / dt, abs=1.01)
    assert np.all(executed[held][:, vy] == 0) and np.all(executed[held][:, C.IDX["wz"]] == 0.3)  # turn kept
    rest = np.setdiff1d(np.arange(len(schedule)), held)
    np.testing.assert_array_equal(executed[rest], np.array(schedule)[rest])  # the second walk-on is not held
    short = Hesitation(3.0, seed=7)  # a stop shorter than MIN_STAND_S is no stop
    blips = [walk] * 10 + [stand] * 5 + [walk] * 50
    assert all(np.array_equal(short(c, c, i * dt), c) for i, c in enumerate(blips)) and short.count == 0
    assert all(np.array_equal(Hesitation(0.0, 7)(c, c, i * dt), c) for i, c in enumerate(schedule))
    with pytest.raises(ValueError, match="hesitation"):
        Hesitation(-1.0, 7)


def test_no_hesitation_before_the_sliding_bar():
    """The bar comes back: its walk-on is a window, so the expert planner does not hesitate there."""
    from types import SimpleNamespace

    from tasks.loop import ExpertPlanner

    planner = ExpertPlanner(hesitate=3.0)
    for kind, expect in (("sliding_bar", 0.0), ("rolling_ball", 3.0), ("static", 3.0)):
        planner.reset(SimpleNamespace(name="go_avoid", seed=1, layout={"kind": kind}))
        assert planner.hesitation.max_s == expect
    planner.reset(SimpleNamespace(name="go_to", seed=1, layout={}))
    assert planner.hesitation.max_s == 3.0


@needs_walker
def test_hesitating_collection_keeps_the_label_walking_on(tmp_path):
    """--hesitate on a rolling-ball episode: the robot stands on after the ball has passed, the label says walk."""
    from locomotion import commands as C

    seed = next(s for s in range(2000, 2100) if go_avoid_obstacle(s) == "rolling_ball")
    out = tmp_path / "ds"
    collect(out, ["go_avoid"], ["seen"], 1, workers=1, image_every=10, progress=False, seed_base=seed, hesitate=3.0)
    (entry,) = load_manifest(out)
    assert entry["hesitate"] == 3.0 and entry["success"]
    with np.load(out / entry["path"]) as z:
        labels, executed = z["commands"][:, C.IDX["vx"]], z["executed"][:, C.IDX["vx"]]
    held = (executed == 0) & (labels > 0.1)
    assert held.sum() * 0.02 == pytest.approx(entry["hesitation_s"], abs=0.05) and held.sum() > 0


def test_bar_waits_counts_the_expert_standing_before_the_bar(tmp_path):
    import sys

    sys.path.insert(0, "scripts")
    from bar_waits import bar_waits

    from tasks.go_avoid import bar_motion

    with bar_motion("sliding"):  # bar_waits reads sliding-bar data under any default
        seed = next(s for s in range(100) if go_avoid_obstacle(s) == "sliding_bar")
    path = fake_episode(tmp_path, "go_avoid", seed, steps=200)  # commands: vx = step index, position 0
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files if k != "meta"}
    arrays["commands"][:, 0] = np.where(np.arange(200) < 100, 0.0, 0.7)  # stands for 2 s, then walks
    from tasks.dataset import read_meta

    write_episode(path, arrays, read_meta(path))
    out = bar_waits(tmp_path)
    assert out["episodes"] == 1
    assert (100 - 26) * 0.02 - 1e-9 <= out["standing_s"] <= (100 - 25) * 0.02 + 1e-9  # the first 0.5 s does not count
    assert 0 <= out["standing_bar_aside_s"] <= out["standing_s"]


@needs_walker
def test_go_avoid_with_a_row_of_balls_is_collected_and_evaluated_as_asked(tmp_path, monkeypatch):
    """--go-avoid-balls K reaches the episodes of `tasks.collect` and `tasks.evaluate` (their
    workers build go_avoid with K balls) and is recorded, as is the default (DEFAULT_BALL_COUNT) when
    none is asked for."""
    import tasks.go_avoid as go_avoid
    from tasks.evaluate import evaluate

    monkeypatch.setattr(go_avoid, "BALL_COUNT", go_avoid.BALL_COUNT)  # in-process workers set it: restored
    monkeypatch.setattr(go_avoid, "BAR_MOTION", go_avoid.BAR_MOTION)
    seed = next(s for s in range(100, 200) if _is_ball(s))
    bar = next(m for m in go_avoid.BAR_MOTIONS if m != go_avoid.DEFAULT_BAR_MOTION)
    out = tmp_path / "ds"
    other = 1 if go_avoid.DEFAULT_BALL_COUNT != 1 else 3  # a count that is not the default
    asked = {"go_avoid_balls": other, "go_avoid_bar": bar}
    collect(out, ["go_avoid"], ["seen"], 1, workers=1, progress=False, seed_base=seed, **asked)
    (entry,) = load_manifest(out)
    assert entry["go_avoid_balls"] == other and go_avoid.BALL_COUNT == other
    assert entry["go_avoid_bar"] == bar == go_avoid.BAR_MOTION
    summary = evaluate("expert", ["go_avoid"], ["seen"], 1, seed=seed, workers=1, progress=False, save=False)
    assert summary["go_avoid_balls"] == go_avoid.BALL_COUNT == go_avoid.DEFAULT_BALL_COUNT  # the default, recorded
    assert summary["go_avoid_bar"] == go_avoid.BAR_MOTION == go_avoid.DEFAULT_BAR_MOTION
    summary = evaluate(
        "expert", ["go_avoid"], ["seen"], 1, seed=seed, workers=1, progress=False, save=False, go_avoid_balls=other
    )
    assert summary["go_avoid_balls"] == other
    assert summary["episodes_by_variant"]["go_avoid"]["seen"] == {"rolling_ball": 1}
    with pytest.raises(SystemExit, match="go-avoid-balls"):
        evaluate("expert", ["go_avoid"], ["seen"], 1, workers=1, progress=False, save=False, go_avoid_balls=0)
    with pytest.raises(SystemExit, match="go-avoid-bar"):
        evaluate("expert", ["go_avoid"], ["seen"], 1, workers=1, progress=False, save=False, go_avoid_bar="wobbly")


@pytest.mark.parametrize("module", ["tasks.collect", "tasks.evaluate", "tasks.sweep"])
def test_a_bad_go_avoid_option_is_a_usage_error_before_anything_runs(module, capsys):
    """The three CLIs share `--go-avoid-balls` and `--go-avoid-bar` (tasks.go_avoid.add_go_avoid_arguments):
    0 or a non-integer count, or an unknown bar motion, stops argparse with a message naming the option."""
    import importlib

    main = importlib.import_module(module).main
    for option, bad in (("--go-avoid-balls", "0"), ("--go-avoid-balls", "two"), ("--go-avoid-bar", "wobbly")):
        with pytest.raises(SystemExit) as exc:
            main([option, bad])
        assert exc.value.code == 2 and option in capsys.readouterr().err


def _is_ball(seed: int) -> bool:
    task = make_task("go_avoid", "seen", seed, render=False)
    task.generate(seed)
    return task.layout["kind"] == "rolling_ball"
