"""The asynchronous loop, latency models, instruction files and the main job."""

import json
import sys

import numpy as np
import pytest

from locomotion import commands as cmds
from locomotion.policy import SHIPPED_WALKER, WalkerPolicy, load_walker
from tasks import make_task
from tasks.latency import load_profiles, make_latency
from tasks.loop import run_episode
from tests.bounded import run_bounded

needs_walker = pytest.mark.skipif(not SHIPPED_WALKER.is_file(), reason="no shipped walker yet")


class FakePlanner:
    """Answers query k with a chunk whose vx encodes (k, index in chunk)."""

    name = "fake"

    def __init__(self, chunk=10):
        self.chunk = chunk
        self.k = 0

    def reset(self, task):
        self.k = 0

    def act(self, obs, task):
        out = np.tile(cmds.make_command("trot"), (self.chunk, 1))
        out[:, 0] = 0.01 * self.k + 0.001 * np.arange(self.chunk)  # vx
        self.k += 1
        return out, {"tokens": 4, "wall_time_s": 0.0}


@pytest.fixture(scope="module")
def walker():
    return load_walker() if SHIPPED_WALKER.is_file() else WalkerPolicy()


@pytest.mark.parametrize("latency_s,held", [(0.2, 10), (0.3, 15)])
def test_commands_arrive_at_the_right_simulated_times(walker, latency_s, held):
    task = make_task("go_to", seed=0, walker=walker, render=False)
    res = run_episode(task, FakePlanner(10), seed=0, latency=lambda info: latency_s, max_steps=60)
    # queries are issued when the previous answer arrives; answers arrive latency_s later
    np.testing.assert_allclose(res.query_times[:3], [0.0, latency_s, 2 * latency_s], atol=1e-6)
    np.testing.assert_allclose(res.arrival_times[:2], [latency_s, 2 * latency_s], atol=1e-6)
    vx = np.array(res.record["commands"])[:, 0]
    first = int(round(latency_s / 0.02))
    assert np.all(vx[:first] == 0.0)  # nothing arrived yet: the nominal hold command
    np.testing.assert_allclose(vx[first : first + 10], 0.001 * np.arange(10), atol=1e-9)  # chunk 0, in order
    if latency_s > 0.2:  # the chunk (0.2 s) ran out before the next answer: the last command is held
        np.testing.assert_allclose(vx[first + 10 : first + 15], 0.009, atol=1e-9)
    assert res.held_steps >= held


@pytest.mark.parametrize("latency_s", [0.045, 0.125, 0.2])
def test_a_planner_is_told_the_step_its_answer_starts_at(walker, latency_s):
    """An answer arriving between two control steps starts at the next one; a latency-reading
    planner (vla.Planner.expect_latency) is told that many steps, the shift its labels had."""
    from types import SimpleNamespace

    from vla.planner import Planner

    task = make_task("go_to", seed=0, walker=walker, render=False)
    res = run_episode(task, FakePlanner(10), seed=0, latency=lambda info: latency_s, max_steps=20)
    told = SimpleNamespace()
    Planner.expect_latency(told, latency_s)
    assert res.arrival_times[0] == pytest.approx(told.latency_steps * 0.02)
    vx = np.array(res.record["commands"])[:, 0]
    assert vx[told.latency_steps + 1] == pytest.approx(0.001)  # chunk 0's second command, one step on


def test_no_latency_answers_at_once(walker):
    task = make_task("go_to", seed=0, walker=walker, render=False)
    res = run_episode(task, FakePlanner(1), seed=0, max_steps=20)
    assert res.queries == 20 and res.held_steps == 0


def test_latency_profiles_give_the_documented_rates():
    fuyu = load_profiles()["fuyu-8b"]
    assert fuyu.query_rate_hz(12) == pytest.approx(2.0)  # QUART: 12 tokens per query
    assert fuyu.query_rate_hz(4) == pytest.approx(5.0)  # QUART-Online-10: 4 ACD tokens
    assert 10 * fuyu.query_rate_hz(4) == pytest.approx(50.0)  # = the 50 Hz controller
    assert make_latency("none")({"tokens": 12}) == 0.0
    assert make_latency("measured")({"wall_time_s": 0.03}) == pytest.approx(0.03)
    assert make_latency("fuyu-8b", scale=2.0)({"tokens": 12}) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="unknown latency"):
        make_latency("gpt-9")


def test_instructions_file_round_trips(tmp_path):
    from tasks.evaluate import load_instructions

    spec = [
        {"task": "go_to", "split": "seen", "instructions": ["walk over to the red ball", "red ball please"]},
        {"task": "crawl", "instruction": "get under that bar"},
    ]
    for name, text in (
        ("i.json", json.dumps(spec)),
        ("i.yaml", "instructions:\n" + "".join(f"  - {json.dumps(s)}\n" for s in spec)),
    ):
        (tmp_path / name).write_text(text)
        items = load_instructions(tmp_path / name)
        assert [i["instruction"] for i in items] == [
            "walk over to the red ball",
            "red ball please",
            "get under that bar",
        ]
        assert items[2]["split"] == "seen"
    (tmp_path / "bad.yaml").write_text("- task: teleport\n  instruction: x\n")
    with pytest.raises(SystemExit, match="unknown task"):
        load_instructions(tmp_path / "bad.yaml")
    (tmp_path / "bad2.yaml").write_text("- task: go_to\n")
    with pytest.raises(SystemExit, match="instruction"):
        load_instructions(tmp_path / "bad2.yaml")


def test_bad_evaluate_arguments_fail_before_simulating(tmp_path):
    from tasks.evaluate import main

    with pytest.raises(SystemExit, match="unknown planner"):
        main(["--planner", "gpt", "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match="missing.pt"):
        main(["--planner", str(tmp_path / "missing.pt"), "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match="unknown task"):
        main(["--tasks", "fly", "--out", str(tmp_path)])
    with pytest.raises(SystemExit):
        main(["--latency", "slow", "--out", str(tmp_path)])


@needs_walker
def test_main_job_runs_end_to_end_on_one_episode(tmp_path):
    """The README's main job (shipped planners, fuyu-8b latency), cut to one episode of one task."""
    cmd = [
        sys.executable,
        "-m",
        "tasks.evaluate",
        "--planner",
        "quart,quart-online-10",
        "--latency",
        "fuyu-8b",
        "--tasks",
        "go_to",
        "--episodes",
        "1",
        "--workers",
        "1",
        "--json",
        "--out",
        str(tmp_path),
    ]
    res = run_bounded(cmd, tmp_path / "logs", timeout=400)
    assert res.returncode == 0, res.stderr[-2000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])["planners"]
    assert set(out) == {"quart", "quart-online-10"}
    for name, summary in out.items():
        assert summary["total_episodes"] == 1 and "go_to" in summary["success"]
        info = summary["planner_info"]  # which file gave the figures
        assert info["variant"] == name and info["file"].endswith(f"vla/assets/{name}.pt")
        assert len(info["file_sha256"]) == 16 and info["trained_step"] > 0
    assert out["quart"]["planner_info"]["tokens_per_query"] == 12
    # fuyu-8b: QUART waits 0.5 s for each single command; QUART-Online-10 gets 10 commands
    # per answer of its shipped tokenizer's few tokens (4: 0.2 s)
    from acd import load_tokenizer

    fuyu = load_profiles()["fuyu-8b"]
    assert out["quart"]["query_latency_s"] == pytest.approx(0.5, abs=0.02)
    acd_latency = fuyu({"tokens": load_tokenizer(10).tokens_per_chunk})
    assert out["quart-online-10"]["query_latency_s"] == pytest.approx(acd_latency, abs=0.02)
    assert out["quart-online-10"]["command_rate_hz"] > 5 * out["quart"]["command_rate_hz"]
    assert (tmp_path / "compare_fuyu-8b.md").exists() and (tmp_path / "quart-online-10_fuyu-8b.md").exists()


def test_comparison_table_has_one_row_per_planner():
    from tasks.evaluate import comparison_table, summarize

    def run(task, split, success, rate):
        return {
            "task": task,
            "split": split,
            "success": success,
            "failure": None if success else "timeout",
            "command_rate_hz": rate,
            "queries": 3,
        }

    fast = summarize([run("go_to", "seen", True, 50.0), run("go_to", "unseen_visual", True, 50.0)], "fast", "p")
    slow = summarize([run("go_to", "seen", False, 2.0)], "slow", "p")
    table = comparison_table([fast, slow]).splitlines()
    assert table[0].startswith("| planner | latency | seen | unseen_visual |")
    assert table[2].startswith("| fast | p | 1.00 | 1.00 | 50.0 |")
    assert table[3].startswith("| slow | p | 0.00 | - | 2.0 |")
    from tasks.evaluate import main

    with pytest.raises(SystemExit, match="at least one"):
        main(["--planner", ",", "--tasks", "go_to"])


def test_planner_checkpoint_file_is_a_planner(tmp_path):
    from tasks.evaluate import build_planner, planner_label
    from vla.actions import BinVocab
    from vla.model import VLAConfig, VLAModel
    from vla.planner import save_planner

    vocab = BinVocab()
    cfg = VLAConfig(variant="quart", hidden=32, layers=1, heads=2, mlp=64, text_encoder="hashing")
    save_planner(tmp_path / "run" / "planner.pt", VLAModel(cfg, vocab.vocab_size, 12), vocab=vocab)
    assert build_planner(str(tmp_path / "run" / "planner.pt")).name == "quart"
    assert planner_label(str(tmp_path / "run" / "planner.pt")) == "run-planner"
    assert planner_label("quart") == "quart"


def test_summary_splits_success_by_scene_kind():
    from tasks import make_task
    from tasks.evaluate import markdown_table, summarize

    # go_avoid names its obstacle kind; the other tasks have one kind of scene
    task = make_task("go_avoid", "seen", 100001)
    task.generate(100001)
    assert task.variant() == "rolling_ball"  # seed 100001 draws a rolling ball
    go_to = make_task("go_to", "seen", 100001)
    go_to.generate(100001)
    assert go_to.variant() is None

    def run(variant, success):
        return {
            "task": "go_avoid",
            "split": "seen",
            "success": success,
            "failure": None if success else "collision",
            "command_rate_hz": 50.0,
            "queries": 3,
            "variant": variant,
        }

    summary = summarize([run("static", True), run("static", False), run("rolling_ball", False)], "p", "none")
    assert summary["success_by_variant"] == {"go_avoid": {"seen": {"rolling_ball": 0.0, "static": 0.5}}}
    assert summary["episodes_by_variant"]["go_avoid"]["seen"] == {"rolling_ball": 1, "static": 2}
    assert "static 0.50 (2)" in markdown_table(summary)


class ToldPlanner(FakePlanner):
    """Records the latency the loop tells it before each query."""

    tokens_per_query = 4

    def __init__(self):
        super().__init__(10)
        self.told = None
        self.told_at_query: list[float] = []

    def expect_latency(self, seconds):
        self.told = seconds

    def act(self, obs, task):
        self.told_at_query.append(self.told)
        return super().act(obs, task)


def test_loop_tells_the_planner_its_latency(walker):
    task = make_task("go_to", seed=0, walker=walker, render=False)
    planner = ToldPlanner()
    run_episode(task, planner, seed=0, latency=make_latency("fuyu-8b"), max_steps=30)
    # fuyu-8b: 0.05 + 4 x 0.0375 = 0.2 s, told before the first query and kept after each
    np.testing.assert_allclose(planner.told_at_query, [0.2, 0.2, 0.2])
    run_episode(task, planner, seed=0, latency=make_latency("none"), max_steps=3)
    assert planner.told_at_query[-3:] == [0.0, 0.0, 0.0]


class FramePlanner(FakePlanner):
    """Reads an earlier frame `previous_frame_steps` back; records what each query got."""

    def __init__(self, chunk=10, lag=5):
        super().__init__(chunk)
        self.previous_frame_steps = lag
        self.seen = []

    def act(self, obs, task):
        self.seen.append((int(obs["image"][0, 0, 0]), int(obs["previous_image"][0, 0, 0])))
        return super().act(obs, task)


@pytest.mark.parametrize("lag,latency_s", [(5, 0.0), (5, 0.04), (5, 0.2), (5, 0.5), (10, 0.2), (10, "mixed")])
def test_loop_hands_a_frame_reader_the_frame_k_steps_back(walker, lag, latency_s, monkeypatch):
    task = make_task("go_to", seed=0, walker=walker, image_size=8)
    renders = []

    def render(world, camera, w, h):  # every frame shows the step it was rendered at
        step = int(round(world.time / 0.02))
        renders.append(step)
        return np.full((h, w, 3), step, np.uint8)

    task.reset(0)  # builds the world, whose class every later reset's world shares
    monkeypatch.setattr(type(task.world), "render", render)
    planner = FramePlanner(10, lag)
    delays = iter([0.3, 0.3, 0.06, 0.3, 0.06] * 20)  # "mixed": an answer due sooner than lag steps
    latency = (lambda info: next(delays)) if latency_s == "mixed" else (lambda info: latency_s)
    res = run_episode(task, planner, seed=0, latency=latency, max_steps=80)
    query_steps = [int(round(t / 0.02)) for t in res.query_times]
    assert [now for now, _ in planner.seen] == query_steps
    earlier = [prev for _, prev in planner.seen]
    wanted = [s - lag if s >= lag else s for s in query_steps]
    if latency_s == "mixed":  # where a short delay follows a long one, the newest older frame stands in
        assert all(w - lag <= e <= w for e, w in zip(earlier, wanted, strict=True)) and earlier != query_steps
        assert sum(e == w for e, w in zip(earlier, wanted, strict=True)) >= len(wanted) - 4
    else:
        assert earlier == wanted
    # only the frames a query asks for are rendered: the current and the earlier one when answers are slow
    if latency_s != "mixed" and latency_s >= 0.2:
        assert len(renders) <= 2 * len(query_steps)
