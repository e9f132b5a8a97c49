"""Rendering cost: ms per Twin.render frame, front and wrist, 320x240 and 640x480, along
scripted-expert episodes in the pick_cup scene (with 4x MSAA too, for comparison)."""

from __future__ import annotations

import dataclasses
import time

from benchmarks.common import (
    RESOLUTIONS,
    BenchResult,
    Sizes,
    gl_renderer,
    make_twin,
    run_expert_episode,
    stats_ms,
    table,
)
from robograsp.control.ik import IKController
from robograsp.sim.robot_spec import RobotSpec
from robograsp.sim.scene import SceneConfig
from robograsp.tasks.registry import get_task
from robograsp.tasks.seeding import draw_scene


def _render_variants() -> list[tuple[int, int, dict[str, int]]]:
    """(width, height, extra SceneConfig fields): both sizes with the scene's defaults, and
    with 4x multisampling where SceneConfig offers it (for comparison)."""
    out: list[tuple[int, int, dict[str, int]]] = [(w, h, {}) for w, h in RESOLUTIONS]
    if "msaa_samples" in {f.name for f in dataclasses.fields(SceneConfig)}:
        default = SceneConfig().msaa_samples  # type: ignore[attr-defined]
        if default != 4:
            out += [(w, h, {"msaa_samples": 4}) for w, h in RESOLUTIONS]
    return out


def bench_render(robot: RobotSpec, sizes: Sizes) -> BenchResult:
    ik = IKController(robot)
    default_msaa = getattr(SceneConfig(), "msaa_samples", None)
    results: dict[str, object] = {"scene": "pick_cup / grey_mug", "frames_per_camera":
                                  sizes.render_frames, "default_msaa_samples": default_msaa}
    cases: list[dict[str, object]] = []
    results["cases"] = cases
    rows = []
    for width, height, extra in _render_variants():
        msaa = extra.get("msaa_samples", default_msaa)
        twin = make_twin(robot, "pick_cup", "grey_mug", 0,
                         SceneConfig(image_width=width, image_height=height, **extra))
        try:
            times: dict[str, list[float]] = {c: [] for c in twin.cameras}
            first: dict[str, float] = {}
            for cam in twin.cameras:  # the first call creates the GL context and renderer
                t0 = time.perf_counter()
                twin.render(cam)
                first[cam] = time.perf_counter() - t0
            results.setdefault("gl_renderer", gl_renderer())

            def on_step(_i: int) -> None:
                for cam in twin.cameras:  # front, wrist alternate, as when recording
                    if len(times[cam]) < sizes.render_frames:
                        t0 = time.perf_counter()
                        twin.render(cam)
                        times[cam].append(time.perf_counter() - t0)

            episode = 0
            while min(len(v) for v in times.values()) < sizes.render_frames:
                draw = draw_scene(get_task("pick_cup"), "demo", 0, episode, "grey_mug")
                twin.reset(draw.placement)
                run_expert_episode(twin, ik, draw.rng, 10.0,
                                   on_step)
                episode += 1
        finally:
            twin.close()
        for cam in times:
            s = stats_ms(times[cam])
            cases.append({"camera": cam, "width": width, "height": height,
                          "msaa_samples": msaa, "scene_default": not extra,
                          "first_frame_ms": first[cam] * 1e3, **s})
            rows.append((cam, f"{width}x{height}",
                         f"{msaa}" + (" (default)" if not extra else ""), s["n"], s["p50"],
                         s["p99"], s["mean"], first[cam] * 1e3, 1e3 / s["mean"]))
    md = ("### Rendering (Twin.render, pick_cup scene, frames along expert episodes)\n\n"
          f"GL renderer: {results.get('gl_renderer')}\n\n"
          + table(("camera", "size", "MSAA", "frames", "p50 ms", "p99 ms", "mean ms",
                   "first frame ms", "frames/s"), rows))
    return results, md
