"""PickGoods-shuffled: the items change slots, so only the prompt box says where the asked-for
item is; and prompts are drawn the way an operator drags them, never the true box."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from robograsp.collect import CollectConfig, _run_episode, collect, demo_scene
from robograsp.control.ik import IKController
from robograsp.data.reader import EpisodeReader
from robograsp.evaluation.evaluate import schedule
from robograsp.prompt import PromptBox, PromptError, draw_like_an_operator
from robograsp.sim.robot_spec import load_robot_spec
from robograsp.sim.twin import Twin
from robograsp.tasks.registry import get_task

TASK = get_task("pick_goods_shuffled")


def _inside(point_box: np.ndarray, box: tuple[float, ...]) -> bool:
    """Is the centre of normalised box `point_box` inside normalised box `box`?"""
    return abs(point_box[1] - box[1]) <= box[3] / 2 and abs(point_box[2] - box[2]) <= box[4] / 2


def test_every_item_visits_every_slot_equally() -> None:
    for target in TASK.targets:
        assert len(set(target.layouts)) == 24
        slots = Counter(layout[target.present.index(target.name)] for layout in target.layouts)
        assert sorted(slots.values()) == [6, 6, 6, 6], slots
    # Demos as `collect` schedules them: in 96 episodes each item is asked for 24 times,
    # 6 in each slot, so a memorised slot is right a quarter of the time.
    where: Counter = Counter()
    for i in range(96):
        name, placement, _ = demo_scene(TASK, None, 0, i)
        where[(name, round(placement.positions[name][1], 1))] += 1
    assert len(where) == 16 and set(where.values()) == {6}, where


def test_a_drawn_prompt_is_loose_off_centre_and_names_only_its_item() -> None:
    """Around every item of seen and held-out scenes, 5 drawings each: the item's centre is
    inside, no other item's is, and the box is never the true box."""
    robot = load_robot_spec("rg6")
    for i in range(12):
        split = "seen" if i % 2 else "held-out"
        name, placement = schedule(TASK.name, None, 1000, i, split)
        with Twin(robot, TASK, name, placement) as twin:
            true = twin.grasp_box(name)
            others = [twin.grasp_box(o) for o in TASK.target(name).present if o != name]
            for k in range(5):
                drawn = draw_like_an_operator(true, TASK.class_names.index(name), 640, 480,
                                              np.random.default_rng([i, k]))
                assert isinstance(drawn, PromptBox) and drawn.source == "drawn"
                box = drawn.grasp_box()
                assert _inside(true, box) and not any(_inside(o, box) for o in others)
                assert box[3] > true[3] and box[4] > true[4]  # loose, never tight
                assert not np.allclose(box[1:3], true[1:3], atol=1e-4)  # off-centre
                assert box[0] == TASK.class_names.index(name)
    with pytest.raises(PromptError, match="not in view"):
        draw_like_an_operator(np.array([0, 0.5, 0.5, 0.0, 0.0, 0.0]), 0, 640, 480,
                              np.random.default_rng(0))


def test_demos_store_a_drawn_prompt_and_the_expert_picks_any_order(tmp_path: Path) -> None:
    """Collected demos carry an operator-drawn prompt around their target (not the true
    box), and the expert lifts the target in seen and held-out orders alike (96/96 when
    the variant was built: 48 demo-stream and 48 held-out scenes)."""
    result = collect(CollectConfig(task=TASK.name, episodes=2, out=tmp_path, seed=5),
                     progress=False)
    assert result.successes == 2
    for path in result.paths:
        with EpisodeReader(path) as r:
            prompt = np.asarray(r.meta.prompt_box)
            true = r.array("observations/grasp_box")[0]
        assert _inside(true, tuple(prompt)) and not np.allclose(prompt, true, atol=1e-4)
    robot = load_robot_spec("rg6")
    ik = IKController(robot)
    cfg = CollectConfig(task=TASK.name, episodes=1, out=tmp_path / "unused", record=False)
    for i in range(2):
        name, placement = schedule(TASK.name, None, 1000, i, "held-out")
        with Twin(robot, TASK, name, placement, cfg.scene) as twin:
            ok, *_ = _run_episode(cfg, TASK, twin, ik, np.random.default_rng(i),
                                  placement.index)
        assert ok, (name, placement.positions)
