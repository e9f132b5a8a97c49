"""`robograsp reproduce`: the paper's ablation (DP vs RoboGrasp, TSR and GSR) end to end in
the twin.

Per task: collect expert demos in the paper's proportions -> train the grasp detector ->
auto-label every frame -> train DP and RoboGrasp on identical data, `train_seeds` runs
each -> evaluate every run on seen layouts and on held-out placements (regions no demo
used), DP and RoboGrasp of seed k on the same placements -> results.md / results.csv /
charts.

Every stage records what it produced and how long it took in OUT/stages/<stage>.json, after
its outputs are complete; a rerun skips a stage whose record exists and whose outputs are
still there, so an interrupted run resumes where it stopped. Training and evaluation run as
`robograsp` subprocesses (`parallel` at a time, one torch thread each): a crash in one is
reported in its log and does not take the pipeline down.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import MISSING, asdict, dataclass, field, fields
from pathlib import Path

from robograsp.collect import CollectConfig, collect
from robograsp.errors import ConfigError, RoboGraspError
from robograsp.evaluation.reproduce_plan import (
    MODELS,
    TASKS,
    ReproducePreset,
    demos_for,
    eval_episodes_for,
    uses_detector,
)
from robograsp.evaluation.reproduce_report import write_report
from robograsp.tasks.registry import get_task
from robograsp.tasks.spec import PLACEMENT_SPLITS

SEED_COLLECT = 1
SEED_EVAL = 1000


class StageError(RoboGraspError):
    """A pipeline stage failed; its log is named in the message."""


@dataclass
class Pipeline:
    out: Path
    preset: ReproducePreset
    tasks: tuple[str, ...] = TASKS
    log: Callable[[str], None] = field(default=lambda msg: print(msg, file=sys.stderr,
                                                                 flush=True))

    def __post_init__(self) -> None:
        # Absolute, so stage records (weights, run folders) stay valid from any directory.
        self.out = Path(self.out).resolve()
        (self.out / "stages").mkdir(parents=True, exist_ok=True)
        (self.out / "logs").mkdir(parents=True, exist_ok=True)
        self._check_preset()

    def _check_preset(self) -> None:
        """A folder is resumed only with the preset it started with: its finished stages
        are reused as they are, so a changed setting would mix two pipelines in one table.
        `parallel` is free (it changes the wall time, not the results)."""
        path = self.out / "preset.json"
        mine = {k: v for k, v in json.loads(json.dumps(asdict(self.preset))).items()
                if k != "parallel"}
        if not path.exists():
            if any((self.out / "stages").iterdir()):
                return  # a folder from before this record: nothing to hold it to
            tmp = path.with_suffix(".tmp")
            tmp.write_text(json.dumps(mine, indent=2))
            os.replace(tmp, path)
            return
        try:
            theirs = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ConfigError(f"{path}: unreadable ({exc}); it records the preset this "
                              "folder was started with") from exc
        # A setting added after the folder was started ran at its default there.
        defaults = {f.name: f.default for f in fields(ReproducePreset)
                    if f.default is not MISSING}
        theirs = {k: theirs.get(k, defaults.get(k)) for k in set(mine) | set(theirs)}
        changed = sorted(k for k in theirs if mine.get(k) != theirs[k])
        if changed:
            detail = ", ".join(f"{k}: {theirs.get(k)!r} -> {mine.get(k)!r}" for k in changed)
            raise ConfigError(f"{self.out} was started with another preset ({detail}); "
                              "resume it with the same options, or use a new --out")

    # --- stage bookkeeping --------------------------------------------------------------
    def _record_path(self, stage: str) -> Path:
        return self.out / "stages" / f"{stage.replace('/', '__')}.json"

    def done(self, stage: str, outputs: list[Path]) -> dict | None:
        path = self._record_path(stage)
        if not path.exists():
            return None
        try:
            record = json.loads(path.read_text())
        except json.JSONDecodeError:
            return None
        return record if all(p.exists() for p in outputs) else None

    def _finish(self, stage: str, t0: float, **info: object) -> dict:
        record = {"stage": stage, "wall_s": time.perf_counter() - t0,
                  "finished": time.strftime("%Y-%m-%dT%H:%M:%S"), **info}
        tmp = self._record_path(stage).with_suffix(".tmp")
        tmp.write_text(json.dumps(record, indent=2, default=str))
        os.replace(tmp, self._record_path(stage))
        return record

    # --- stages -------------------------------------------------------------------------
    def episodes_dir(self, task: str) -> Path:
        return self.out / "episodes" / task

    def collect_stage(self, task: str) -> dict:
        stage = f"collect/{task}"
        marker = self.episodes_dir(task)
        if (rec := self.done(stage, [marker])) is not None:
            return rec
        t0 = time.perf_counter()
        spec = get_task(task)
        counts = {}
        for k, target in enumerate(spec.targets):
            n = demos_for(target, self.preset)
            out = self.episodes_dir(task) / target.name
            # A partial earlier attempt leaves files behind; start this target clean.
            for old in out.glob("*.hdf5"):
                old.unlink()
            self.log(f"[reproduce] collect {task}/{target.name}: {n} demos")
            res = collect(CollectConfig(task=task, episodes=n, out=out, target=target.name,
                                        seed=SEED_COLLECT * 1000 + k), progress=False)
            counts[target.name] = {"episodes": res.episodes, "successes": res.successes}
        return self._finish(stage, t0, episodes=counts, seed=SEED_COLLECT)

    def detector_stage(self, task: str) -> dict | None:
        if not uses_detector(task):
            return None
        from robograsp.detection.export import ExportConfig, export_yolo_dataset
        from robograsp.detection.train import DetectorTrainConfig, train_detector

        stage = f"detector/{task}"
        weights = self.out / "detector" / task / "run" / "weights" / "best.pt"
        if (rec := self.done(stage, [weights])) is not None:
            return rec
        t0 = time.perf_counter()
        root = self.out / "detector" / task
        shutil.rmtree(root / "yolo", ignore_errors=True)  # frames of an interrupted attempt
        export = export_yolo_dataset(ExportConfig(dirs=(self.episodes_dir(task),),
                                                  out=root / "yolo",
                                                  frames=self.preset.detector_frames,
                                                  obb=self.preset.reads_angle(task)))
        overrides = {k: v for k, v in (("epochs", self.preset.detector_epochs_for(task)),
                                       ("imgsz", self.preset.detector_imgsz)) if v is not None}
        self.log(f"[reproduce] detector {task}: {export.train_frames} train / "
                 f"{export.val_frames} val frames")
        result = train_detector(DetectorTrainConfig(data=export.data_yaml, out=root / "run",
                                                    **overrides), verbose=False)
        return self._finish(stage, t0, **result.to_json(),
                            train_frames=export.train_frames, val_frames=export.val_frames)

    def label_stage(self, task: str, detector: dict | None) -> dict | None:
        if detector is None:
            return None
        from robograsp.detection.label import label_episodes

        stage = f"label/{task}"
        if (rec := self.done(stage, [self.episodes_dir(task)])) is not None:
            return rec
        t0 = time.perf_counter()
        res = label_episodes(self.episodes_dir(task), Path(str(detector["weights"])))
        return self._finish(stage, t0, **asdict(res))

    def run_dir(self, task: str, model: str, seed: int) -> Path:
        return self.out / "policies" / task / model / f"seed{seed}"

    def _subprocess(self, stage: str, args: list[str]) -> subprocess.Popen:
        log = open(self.out / "logs" / f"{stage.replace('/', '__')}.log", "w")
        env = {**os.environ, "OMP_NUM_THREADS": "1"}
        return subprocess.Popen([sys.executable, "-m", "robograsp.cli", *args], stdout=log,
                                stderr=subprocess.STDOUT, env=env)

    def _run_parallel(self, jobs: list[tuple[str, list[str], list[Path], dict]]) -> dict:
        """Run (stage, args, outputs, info) jobs `parallel` at a time; skip the done ones."""
        records: dict[str, dict] = {}
        pending = []
        for stage, args, outputs, info in jobs:
            rec = self.done(stage, outputs)
            if rec is not None:
                records[stage] = rec
            else:
                pending.append((stage, args, outputs, info))
        running: list[tuple[str, subprocess.Popen, float, dict]] = []
        failures = []
        while pending or running:
            while pending and len(running) < max(1, self.preset.parallel):
                stage, args, _outputs, info = pending.pop(0)
                self.log(f"[reproduce] {stage} ...")
                running.append((stage, self._subprocess(stage, args), time.perf_counter(), info))
            time.sleep(0.5)
            for item in list(running):
                stage, proc, t0, info = item
                if proc.poll() is None:
                    continue
                running.remove(item)
                if proc.returncode != 0:
                    failures.append(f"{stage} (exit {proc.returncode}, log "
                                    f"{self.out / 'logs' / (stage.replace('/', '__') + '.log')})")
                    continue
                records[stage] = self._finish(stage, t0, **info)
                self.log(f"[reproduce] {stage} done in {records[stage]['wall_s']:.0f} s")
        if failures:
            raise StageError("stage(s) failed: " + "; ".join(failures))
        return records

    def train_args(self, task: str, model: str, seed: int) -> list[str]:
        """The `robograsp train` command line of one model and seed on `task`."""
        run = self.run_dir(task, model, seed)
        args = ["train", "--policy", model, "--data", str(self.episodes_dir(task)),
                "--preset", self.preset.policy_preset, "--out", str(run),
                "--threads", "1", "--seed", str(seed),
                "--precision", self.preset.precision, "--json"]
        if self.preset.channels_last:
            args.append("--channels-last")
        if model == "robograsp":
            args += ["--box-conditioning", self.preset.box_conditioning]
            if self.preset.reads_angle(task):
                args.append("--box-angle")
            if self.preset.box_grasp_type:
                args.append("--box-grasp-type")
        if self.preset.policy_steps is not None:
            args += ["--steps", str(self.preset.policy_steps)]
        if run.exists() and (run / "checkpoints" / "last.pt").exists():
            args.append("--resume")
        return args

    def train_stage(self, task: str) -> dict:
        jobs = []
        # Seed by seed, so DP and RoboGrasp of one seed train side by side.
        for seed in range(self.preset.train_seeds):
            for model in MODELS:
                run = self.run_dir(task, model, seed)
                args = self.train_args(task, model, seed)
                jobs.append((f"train/{task}/{model}/seed{seed}", args,
                             [run / "checkpoints" / "last.pt"],
                             {"run_dir": str(run), "seed": seed}))
        return self._run_parallel(jobs)

    def eval_path(self, task: str, model: str, seed: int, split: str) -> Path:
        return self.out / "eval" / task / f"{model}_seed{seed}_{split}.json"

    def eval_stage(self, task: str, detector: dict | None) -> dict:
        """One `robograsp eval` per model, training seed and placement split over all
        targets (round-robin), n rollouts per target. The runs of seed k meet the
        placements of evaluation seed SEED_EVAL + k: DP and RoboGrasp the same ones, the
        seeds different ones, none a demo's."""
        jobs = []
        for seed in range(self.preset.train_seeds):
            for split in PLACEMENT_SPLITS:
                for model in MODELS:
                    path = self.eval_path(task, model, seed, split)
                    jobs.append((f"eval/{task}/{model}/seed{seed}/{split}",
                                 self.eval_args(task, model, seed, split, detector), [path],
                                 {"report": str(path), "seed": seed, "split": split}))
        return self._run_parallel(jobs)

    def eval_args(self, task: str, model: str, seed: int, split: str,
                  detector: dict | None) -> list[str]:
        """The `robograsp eval` command line of one model, training seed and split."""
        n = eval_episodes_for(split, self.preset) * len(get_task(task).targets)
        args = ["eval", "--checkpoint", str(self.run_dir(task, model, seed)),
                "--task", task, "--episodes", str(n),
                "--seed", str(SEED_EVAL + seed), "--placements", split,
                "--max-seconds", str(self.preset.max_seconds),
                "--out", str(self.eval_path(task, model, seed, split))]
        if model == "robograsp" and detector is not None:
            args += ["--detector", str(detector["weights"])]
        if model == "robograsp" and self.preset.box_guidance != 1.0:
            args += ["--box-guidance", repr(self.preset.box_guidance)]
        return args

    def run(self) -> Path:
        t0 = time.perf_counter()
        stages: dict[str, object] = {}
        for task in self.tasks:
            stages[f"collect/{task}"] = self.collect_stage(task)
            detector = self.detector_stage(task)
            stages[f"detector/{task}"] = detector
            stages[f"label/{task}"] = self.label_stage(task, detector)
            stages.update(self.train_stage(task))
            stages.update(self.eval_stage(task, detector))
        report = write_report(self.out, self.preset, self.tasks, stages,
                              total_wall_s=time.perf_counter() - t0)
        self.log(f"[reproduce] results in {report}")
        return report
