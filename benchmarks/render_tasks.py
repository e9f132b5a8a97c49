"""Draw one picture per task: front and wrist camera side by side, grasp boxes on the front.

    python -m benchmarks.render_tasks [--out docs/images] [--moment approach|close]
                                      [--width 640 --height 480] [--check]

Each task's scripted expert records episodes with robograsp.collect into a temporary folder;
they are read back with EpisodeReader and one mid-episode step is drawn: by default the
first with the tool above the grasp point, about to descend (the fingers do not yet hide
the grasp region), with --moment close the step before the gripper is commanded closed. On
the front image: the target's ground-truth grasp box (/observations/grasp_box) as a thick
rectangle with its class name, and for prompted tasks (pick_goods) every object's box
(/observations/object_boxes) as thin ones. pick_cup has a row per target (one cup per
episode, each with its own grasp strategy); the other tasks have one row.

--check draws nothing: it renders every grasp region as a lone box with MuJoCo's own camera
and compares the rendered pixel bounds with /observations/grasp_box's projection.
"""

from __future__ import annotations

import robograsp  # noqa: F401  (sets MUJOCO_GL before anything imports mujoco)

import argparse
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from robograsp.collect import CollectConfig, collect
from robograsp.data import schema
from robograsp.data.reader import EpisodeReader
from robograsp.sim.scene import SceneConfig
from robograsp.tasks.registry import TASKS
from robograsp.tasks.seeding import draw_scene

ROOT = Path(__file__).resolve().parent.parent
TARGET_COLOR = (255, 40, 200)  # RGB, magenta: stands out on wood, grey, blue, red, green
OTHER_COLOR = (0, 230, 255)  # RGB, cyan
FONT = cv2.FONT_HERSHEY_SIMPLEX
FULL_CLOSE = 0.999  # gripper command of "close"


def _box_pixels(box: np.ndarray, width: int, height: int) -> tuple[int, int, int, int]:
    """(u0, v0, u1, v1) [px] of a normalised (class, cx, cy, w, h, conf) grasp box."""
    _, cx, cy, w, h, _ = (float(v) for v in box)
    return (int(round((cx - w / 2) * width)), int(round((cy - h / 2) * height)),
            int(round((cx + w / 2) * width)) - 1, int(round((cy + h / 2) * height)) - 1)


def _label(img: np.ndarray, text: str, org: tuple[int, int], color: tuple[int, int, int],
           scale: float, below: bool = False) -> None:
    """Text on a black patch: its top-left corner at `org`, or (below=True) just under the
    row org[1] so that it never covers a box drawn above it."""
    (tw, th), base = cv2.getTextSize(text, FONT, scale, 1)
    y_top = org[1] + 3 if below else org[1]
    x = int(np.clip(org[0], 1, max(img.shape[1] - tw - 2, 1)))
    y = int(np.clip(y_top + th + 2, th + 2, img.shape[0] - base - 1))  # baseline
    cv2.rectangle(img, (x - 1, y - th - 2), (x + tw + 1, y + base), (0, 0, 0), -1)
    cv2.putText(img, text, (x, y), FONT, scale, color, 1, cv2.LINE_AA)


def draw_boxes(front: np.ndarray, target_box: np.ndarray, class_names: Sequence[str],
               object_boxes: np.ndarray | None) -> np.ndarray:
    """Front image (RGB) with the target box thick and labelled, other boxes thin."""
    img = front.copy()
    h, w = img.shape[:2]
    scale = max(w / 960.0, 0.35)
    target_id = int(target_box[0])
    if object_boxes is not None:
        for box in object_boxes:
            if box[5] <= 0 or int(box[0]) == target_id:
                continue
            u0, v0, u1, v1 = _box_pixels(box, w, h)
            cv2.rectangle(img, (u0, v0), (u1, v1), OTHER_COLOR, 1)
            _label(img, class_names[int(box[0])], (u0, v1), OTHER_COLOR, scale * 0.8,
                   below=True)
    if target_box[5] > 0:
        u0, v0, u1, v1 = _box_pixels(target_box, w, h)
        cv2.rectangle(img, (u0, v0), (u1, v1), TARGET_COLOR, 2)
        _label(img, class_names[target_id], (u0, v1 + 1), TARGET_COLOR, scale, below=True)
    return img


def _caption(img: np.ndarray, text: str) -> np.ndarray:
    out = img.copy()
    _label(out, text, (3, 1), (255, 255, 255), max(img.shape[1] / 960.0, 0.35))
    return out


def pick_step(action: np.ndarray, grip_col: int, moment: str) -> int:
    """The step to draw: "close" = the one before the full-close command (gripper around the
    grasp region), "approach" = the first one with the tool above the grasp point, about to
    descend (the target unoccluded by the fingers)."""
    # The full-close command (1.0): the pre-grasp opening is a partial command of its own
    # (at most 0.45), so only 1.0 marks the closure.
    closing = np.flatnonzero(action[:, grip_col] >= FULL_CLOSE)
    if not closing.size:
        return len(action) // 2
    t_close = int(closing[0])
    if moment == "close":
        return max(t_close - 1, 0)
    # The expert descends vertically onto the grasp point: the tool's xy target equals the
    # grasp point's from the moment it arrives above it; one more step lets the arm catch up.
    xy = action[:t_close + 1, :2]
    above = np.flatnonzero(np.linalg.norm(xy - xy[-1], axis=1) < 1e-6)
    return min(int(above[0]) + 1, t_close - 1) if above.size else max(t_close - 1, 0)


def episode_row(path: Path, moment: str = "approach") -> tuple[np.ndarray, dict[str, object]]:
    """Front (with boxes) | wrist at the step `pick_step` chooses, and what it shows."""
    with EpisodeReader(path) as ep:
        meta = ep.meta
        action = ep.array(schema.ACTION)
        layout = list(meta.action_layout)
        t = pick_step(action[:, [layout.index("x"), layout.index("y"), layout.index("z"),
                                 layout.index("gripper")]], 3, moment)
        box = ep.array(schema.GRASP_BOX)[t]
        boxes = ep.array(schema.OBJECT_BOXES)[t] if TASKS[meta.task].prompted else None
        front = ep.image("front", t)
        wrist = ep.image("wrist", t)
        stamp = float(ep.array(schema.TIMESTAMPS)[t])
        info = {"task": meta.task, "target": meta.target, "step": t, "time_s": stamp,
                "grasp_box": [float(v) for v in box], "success": meta.success,
                "file": path.name}
        if boxes is not None:
            info["object_boxes"] = {meta.class_names[int(b[0])]: [float(v) for v in b]
                                    for b in boxes}
    front = draw_boxes(front, box, meta.class_names, boxes)
    front = _caption(front, f"front  {meta.task}/{meta.target}  step {t} (t = {stamp:.1f} s)")
    if wrist.shape[0] != front.shape[0]:
        wrist = cv2.resize(wrist, (int(wrist.shape[1] * front.shape[0] / wrist.shape[0]),
                                   front.shape[0]))
    wrist = _caption(wrist, "wrist")
    return np.concatenate([front, wrist], axis=1), info


def render_task(task: str, out_dir: Path, width: int, height: int, seed: int,
                work: Path, moment: str = "approach") -> tuple[Path, list[dict[str, object]]]:
    spec = TASKS[task]
    episodes = len(spec.target_names) if task == "pick_cup" else 1
    result = collect(CollectConfig(task=task, episodes=episodes, out=work / task, seed=seed,
                                   scene=SceneConfig(image_width=width, image_height=height)),
                     progress=False)
    rows, infos = [], []
    for path in result.paths:
        row, info = episode_row(path, moment)
        rows.append(row)
        infos.append(info)
    image = np.concatenate(rows, axis=0)
    out = out_dir / f"{task}.png"
    out_dir.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), cv2.cvtColor(image, cv2.COLOR_RGB2BGR),
                       [cv2.IMWRITE_PNG_COMPRESSION, 9]):
        raise OSError(f"could not write {out}")
    return out, infos


def check_projection(width: int, height: int, lifted_step: int = 35) -> float:
    """Compare Twin.grasp_box with MuJoCo's own rendering of each grasp region.

    Every object's grasp region is drawn as a lone box (nothing else in the scene) through
    the front camera; the pixel bounds of what MuJoCo renders must match the projected box
    to within pixel rounding. Checked for every task, target and placement, at rest and
    `lifted_step` control steps into an expert episode (target lifted). Prints each case;
    returns the largest difference [px].
    """
    import mujoco

    from benchmarks.common import run_expert_episode
    from robograsp.control.ik import IKController
    from robograsp.sim.robot_spec import load_robot_spec
    from robograsp.sim.twin import Twin

    robot = load_robot_spec("rg6")
    ik = IKController(robot)
    worst = 0.0

    def compare(twin: Twin, renderer: mujoco.Renderer, label: str) -> None:
        nonlocal worst
        for name in twin.objects:
            region = twin.task.object(name).region
            pose = twin.object_pose(name)
            rot = pose.matrix()[:3, :3]
            renderer.update_scene(twin.data, camera="front")
            scene = renderer.scene
            scene.ngeom = 0
            background = renderer.render().astype(np.int32)
            mujoco.mjv_initGeom(scene.geoms[0], mujoco.mjtGeom.mjGEOM_BOX,
                                np.asarray(region.half, dtype=np.float64),
                                pose.pos + rot @ np.asarray(region.center), rot.reshape(9),
                                np.array([1.0, 0.0, 1.0, 1.0], dtype=np.float32))
            scene.ngeom = 1
            drawn = np.abs(renderer.render().astype(np.int32) - background).sum(-1) > 30
            box = twin.grasp_box(name)
            vs, us = np.nonzero(drawn)
            if not us.size:
                print(f"  {label} {name}: region not in view (box confidence {box[5]:g})")
                continue
            _, cx, cy, w, h, _ = box
            projected = np.array([(cx - w / 2) * width, (cy - h / 2) * height,
                                  (cx + w / 2) * width, (cy + h / 2) * height])
            rendered = np.array([us.min(), vs.min(), us.max() + 1, vs.max() + 1])
            diff = float(np.abs(projected - rendered).max())
            worst = max(worst, diff)
            print(f"  {label:42s} {name:26s} max edge difference {diff:.2f} px")

    for task in TASKS.values():
        for target in task.target_names:
            n = len(task.target(target).layouts)
            for index in range(n):
                placement = draw_scene(task, "demo", 3, index, target, index).placement
                twin = Twin(robot, task, target, placement,
                            SceneConfig(image_width=width, image_height=height))
                renderer = mujoco.Renderer(twin.model, height, width)
                try:
                    where = f"{task.name}/{target} placement {index}"
                    compare(twin, renderer, f"{where} at rest")
                    run_expert_episode(
                        twin, ik, np.random.default_rng(index), 10.0,
                        lambda i: compare(twin, renderer, f"{where} step {i}")
                        if i == lifted_step else None)
                finally:
                    renderer.close()
                    twin.close()
    print(f"largest difference {worst:.2f} px ({width}x{height})")
    return worst


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.render_tasks",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "images")
    parser.add_argument("--tasks", default=",".join(TASKS), help="comma-separated task names")
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--moment", choices=("approach", "close"), default="approach",
                        help="approach: tool above the grasp point, about to descend (default); "
                             "close: the step before the gripper closes")
    parser.add_argument("--check", action="store_true",
                        help="instead of drawing, check the grasp-box projection against "
                             "MuJoCo's rendering of each grasp region; exit 1 if off by > 1.5 px")
    args = parser.parse_args(argv)
    if args.check:
        return 0 if check_projection(args.width, args.height) <= 1.5 else 1
    with tempfile.TemporaryDirectory(prefix="robograsp_render_") as tmp:
        for task in (t.strip() for t in args.tasks.split(",") if t.strip()):
            if task not in TASKS:
                parser.error(f"unknown task {task!r}; valid: {', '.join(TASKS)}")
            out, infos = render_task(task, args.out, args.width, args.height, args.seed,
                                     Path(tmp), args.moment)
            print(f"{out}")
            for info in infos:
                _, cx, cy, w, h, conf = info["grasp_box"]  # type: ignore[misc]
                print(f"  {info['target']:26s} step {info['step']:3d}  box cx {cx:.3f} "
                      f"cy {cy:.3f} w {w:.3f} h {h:.3f} conf {conf:g}  "
                      f"success {info['success']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
