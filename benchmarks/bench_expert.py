"""Scripted-expert success: robograsp.collect.collect(record=False) per task, TSR and GSR per
task and target, against the requirement of >= 95 % over >= 40 episodes per task."""

from __future__ import annotations

import time

from benchmarks.common import BenchResult, Sizes, log, table
from robograsp.collect import CollectConfig, collect

REQUIRED_SUCCESS = 0.95
REQUIRED_EPISODES = 40


def bench_expert(sizes: Sizes, seed: int = 0) -> BenchResult:
    results: dict[str, object] = {"seed": seed, "required_success": REQUIRED_SUCCESS,
                                  "required_episodes": REQUIRED_EPISODES}
    tasks: list[dict[str, object]] = []
    results["tasks"] = tasks
    rows = []
    all_ok = True
    for task_name, n in sizes.expert_episodes.items():
        log(f"expert: {task_name} x {n}")
        t0 = time.perf_counter()
        r = collect(CollectConfig(task=task_name, episodes=n, record=False, seed=seed),
                    progress=False)
        wall = time.perf_counter() - t0
        attempts = sum(s.grasp_attempts for s in r.per_target.values())
        grasps = sum(s.grasp_successes for s in r.per_target.values())
        targets = {}
        for name, s in r.per_target.items():
            tsr = s.successes / s.episodes
            gsr = s.grasp_successes / s.grasp_attempts if s.grasp_attempts else 0.0
            ok = tsr >= REQUIRED_SUCCESS and gsr >= REQUIRED_SUCCESS
            targets[name] = {**vars(s), "tsr": tsr, "gsr": gsr, "meets_95": ok}
            rows.append((task_name, name, s.episodes, f"{100 * tsr:.1f}% ({s.successes})",
                         f"{100 * gsr:.1f}% ({s.grasp_successes}/{s.grasp_attempts})", "",
                         "yes" if ok else "NO"))
        tsr = r.successes / r.episodes
        gsr = grasps / attempts if attempts else 0.0
        ok = (tsr >= REQUIRED_SUCCESS and gsr >= REQUIRED_SUCCESS
              and all(t["meets_95"] for t in targets.values()))
        enough = r.episodes >= REQUIRED_EPISODES
        all_ok &= ok and enough
        tasks.append({
            "task": task_name, "episodes": r.episodes, "successes": r.successes,
            "grasp_attempts": attempts, "grasp_successes": grasps, "tsr": tsr, "gsr": gsr,
            "wall_s": wall, "s_per_episode": wall / r.episodes, "meets_95": ok,
            "enough_episodes": enough, "per_target": targets})
        rows.append((f"**{task_name}**", "**all**", r.episodes,
                     f"**{100 * tsr:.1f}%** ({r.successes})",
                     f"**{100 * gsr:.1f}%** ({grasps}/{attempts})", f"{wall:.1f}",
                     ("yes" if ok else "NO") + ("" if enough else f" (< {REQUIRED_EPISODES} eps)")))
    results["all_meet_requirement"] = bool(all_ok)
    md = (f"### Scripted expert (collect(record=False), seed {seed})\n\n"
          + table(("task", "target", "episodes", "TSR (successes)", "GSR (grasps/attempts)",
                   "wall s", ">= 95%"), rows))
    return results, md
