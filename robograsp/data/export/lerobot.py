"""`robograsp dataset export --format lerobot`: episodes -> a LeRobotDataset v3.0 folder.

Written with pyarrow and PyAV only (no lerobot import), laid out as LeRobot 0.4's
`LeRobotDataset(repo_id, root=OUT)` reads it:

    meta/info.json                       codebase_version "v3.0", fps, features, paths
    meta/stats.json                      per-feature min/max/mean/std/count/q01..q99
    meta/tasks.parquet                   task_index, indexed by the task string (pandas index)
    meta/episodes/chunk-000/file-000.parquet   one row per episode: lengths, indices, video
                                         spans, tasks, per-episode stats, success, source
    data/chunk-CCC/file-FFF.parquet      one row per frame (every feature but the videos)
    videos/<key>/chunk-CCC/file-FFF.mp4  each camera's frames, episodes back to back

Files roll over at LeRobot's size limits (100 MB data, 200 MB video) and 1000 files per
chunk. The export is built in a temp folder beside OUT and renamed at the end.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from tqdm import tqdm

from robograsp.data.export import fields, stats
from robograsp.data.export.source import (
    EpisodeSummary,
    Plan,
    atomic_dir,
    frames,
    load_steps,
    plan_export,
    refuse_existing,
)
from robograsp.data.export.video import CANONICAL, CODECS, VideoWriter, video_info
from robograsp.data.reader import EpisodeReader
from robograsp.errors import ConfigError

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000
DATA_FILES_SIZE_IN_MB = 100
VIDEO_FILES_SIZE_IN_MB = 200
CHUNK_FILE = "chunk-{chunk_index:03d}/file-{file_index:03d}"
DATA_PATH = "data/" + CHUNK_FILE + ".parquet"
VIDEO_PATH = "videos/{video_key}/" + CHUNK_FILE + ".mp4"
EPISODES_PATH = "meta/episodes/" + CHUNK_FILE + ".parquet"
REPO_ID = re.compile(r"^[A-Za-z0-9][\w.-]*/[A-Za-z0-9][\w.-]*$")


@dataclass(frozen=True)
class LeRobotExportConfig:
    root: Path
    out: Path
    repo_id: str | None = None   # default robograsp/<out folder name>
    codec: str = "h264"
    fps: float | None = None     # default: the recorded rate

    def __post_init__(self) -> None:
        if self.codec not in CODECS:
            raise ConfigError(f"unknown --codec {self.codec!r}; valid choices: "
                              f"{', '.join(CODECS)}")
        if self.repo_id is not None and not REPO_ID.match(self.repo_id):
            raise ConfigError(f"--repo-id must look like 'owner/name', got {self.repo_id!r}")

    @property
    def dataset_repo_id(self) -> str:
        return self.repo_id or f"robograsp/{Path(self.out).name}"


@dataclass(frozen=True)
class ExportResult:
    format: str
    out: Path
    episodes: int
    frames: int
    tasks: tuple[str, ...]

    def to_json(self) -> dict[str, object]:
        return {"format": self.format, "out": str(self.out), "episodes": self.episodes,
                "frames": self.frames, "tasks": list(self.tasks)}


def _next(chunk: int, file: int) -> tuple[int, int]:
    """LeRobot's update_chunk_file_indices."""
    return (chunk + 1, 0) if file == CHUNKS_SIZE - 1 else (chunk, file + 1)


def features(plan: Plan) -> dict[str, dict[str, object]]:
    """info.json `features` (video `info` blocks are added once the videos exist)."""
    def vec(names: tuple[str, ...]) -> dict[str, object]:
        return {"dtype": "float32", "shape": [len(names)], "names": list(names)}

    out: dict[str, dict[str, object]] = {}
    for name, width, height in plan.cameras:
        out[fields.camera_key(name)] = {"dtype": "video", "shape": [height, width, 3],
                                        "names": ["height", "width", "channels"]}
    out["observation.state"] = vec(fields.STATE_NAMES)
    out["action"] = vec(plan.action_layout)
    out["observation.grasp_box"] = vec(fields.BOX_NAMES)
    out["observation.grasp_box_pred"] = vec(fields.BOX_NAMES)
    if plan.has_prompt:
        out["observation.prompt_box"] = vec(fields.BOX_NAMES)
    out.update({k: dict(v) for k, v in fields.LEROBOT_DEFAULT_FEATURES.items()})
    return out


def _arrow_schema(feats: dict[str, dict[str, object]]) -> pa.Schema:
    cols = []
    for key, ft in feats.items():
        if ft["dtype"] == "video":
            continue
        dtype = pa.float32() if ft["dtype"] == "float32" else pa.int64()
        shape = ft["shape"]
        cols.append(pa.field(key, dtype if shape == [1] else pa.list_(dtype, shape[0])))
    return pa.schema(cols)


def _fixed(values: np.ndarray, dtype: pa.DataType) -> pa.Array:
    d = values.shape[1]
    flat = pa.array(np.ascontiguousarray(values).reshape(-1), type=dtype)
    return pa.FixedSizeListArray.from_arrays(flat, d)


def _tasks_table(tasks: dict[str, int]) -> pa.Table:
    """meta/tasks.parquet as pandas writes LeRobot's DataFrame (task string as the index)."""
    names = list(tasks)
    table = pa.table({"task_index": pa.array([tasks[t] for t in names], pa.int64()),
                      "__index_level_0__": pa.array(names, pa.large_string())})
    pandas_meta = {
        "index_columns": ["__index_level_0__"],
        "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode",
                            "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": None},
            {"name": None, "field_name": "__index_level_0__", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": None}],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.3",
    }
    return table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})


def _card(repo_id: str, info: dict[str, object]) -> str:
    return (
        "---\nlicense: apache-2.0\ntask_categories:\n- robotics\ntags:\n- LeRobot\n"
        "- robograsp\nconfigs:\n- config_name: default\n  data_files: data/*/*.parquet\n---\n\n"
        f"# {repo_id}\n\nExported by `robograsp dataset export --format lerobot` from RoboGrasp "
        "episodes (see docs/datasets.md).\n\n```python\n"
        "from lerobot.datasets.lerobot_dataset import LeRobotDataset\n"
        f"ds = LeRobotDataset({repo_id!r}, root='<this folder>')\n```\n\n"
        f"## meta/info.json\n\n```json\n{json.dumps(info, indent=4)}\n```\n")


class _Writer:
    def __init__(self, root: Path, plan: Plan, cfg: LeRobotExportConfig) -> None:
        self.root, self.plan, self.cfg = root, plan, cfg
        self.features = features(plan)
        self.schema = _arrow_schema(self.features)
        self.tasks: dict[str, int] = {}
        self.rows: list[dict[str, object]] = []
        self.ep_stats: list[dict[str, dict[str, np.ndarray]]] = []
        self.frames = 0
        self.data_at = (0, 0)
        self.data_writer: pq.ParquetWriter | None = None
        self.data_bytes = 0
        self.video_at = {name: (0, 0) for name, _, _ in plan.cameras}
        self.videos: dict[str, VideoWriter] = {}

    def _data_writer(self, nbytes: int) -> pq.ParquetWriter:
        if self.data_writer is not None and (
                self.data_bytes + nbytes >= DATA_FILES_SIZE_IN_MB * 2**20):
            self.data_writer.close()
            self.data_writer, self.data_bytes = None, 0
            self.data_at = _next(*self.data_at)
        if self.data_writer is None:
            c, f = self.data_at
            path = self.root / DATA_PATH.format(chunk_index=c, file_index=f)
            path.parent.mkdir(parents=True, exist_ok=True)
            self.data_writer = pq.ParquetWriter(path, self.schema, compression="snappy")
        self.data_bytes += nbytes
        return self.data_writer

    def _video(self, name: str, width: int, height: int) -> VideoWriter:
        writer = self.videos.get(name)
        if writer is not None and writer.size >= VIDEO_FILES_SIZE_IN_MB * 2**20:
            writer.close()
            writer = None
            self.video_at[name] = _next(*self.video_at[name])
        if writer is None:
            c, f = self.video_at[name]
            path = self.root / VIDEO_PATH.format(video_key=fields.camera_key(name),
                                                 chunk_index=c, file_index=f)
            writer = self.videos[name] = VideoWriter(path, self.plan.fps, width, height,
                                                     self.cfg.codec)
        return writer

    def add(self, ep_index: int, ep: EpisodeReader, summary: EpisodeSummary) -> None:
        idx = self.plan.steps(summary)
        n = len(idx)
        steps = load_steps(ep, summary, idx)
        task_index = self.tasks.setdefault(summary.task_string, len(self.tasks))
        frame_index = np.arange(n, dtype=np.int64)
        cols: dict[str, np.ndarray] = {
            "observation.state": fields.state(steps.ee_pose, steps.gripper),
            "action": steps.action,
            "observation.grasp_box": steps.grasp_box,
            "observation.grasp_box_pred": steps.grasp_box_pred,
        }
        if self.plan.has_prompt:
            cols["observation.prompt_box"] = steps.prompt_box
        cols |= {
            "timestamp": (frame_index / self.plan.fps).astype(np.float32),
            "frame_index": frame_index,
            "episode_index": np.full(n, ep_index, dtype=np.int64),
            "index": self.frames + frame_index,
            "task_index": np.full(n, task_index, dtype=np.int64),
        }
        arrays = []
        for field in self.schema:
            v = cols[field.name]
            if pa.types.is_fixed_size_list(field.type):
                arrays.append(_fixed(v.astype(np.float32), field.type.value_type))
            else:
                arrays.append(pa.array(v, field.type))
        table = pa.Table.from_arrays(arrays, schema=self.schema)
        data_writer = self._data_writer(table.nbytes)
        data_writer.write_table(table)

        ep_stats = {key: stats.vector_stats(v) for key, v in cols.items()}
        row: dict[str, object] = {
            "episode_index": ep_index, "tasks": [summary.task_string], "length": n,
            "data/chunk_index": self.data_at[0], "data/file_index": self.data_at[1],
            "dataset_from_index": self.frames, "dataset_to_index": self.frames + n,
        }
        sampled = set(stats.sample_indices(n))
        for name, width, height in self.plan.cameras:
            writer = self._video(name, width, height)
            start = writer.frames
            picks = []
            for i, rgb in enumerate(frames(ep, name, idx)):
                writer.write(rgb)
                if i in sampled:
                    picks.append(stats.downsample(rgb.transpose(2, 0, 1)))
            key = fields.camera_key(name)
            c, f = self.video_at[name]
            row |= {f"videos/{key}/chunk_index": c, f"videos/{key}/file_index": f,
                    f"videos/{key}/from_timestamp": start / self.plan.fps,
                    f"videos/{key}/to_timestamp": writer.frames / self.plan.fps}
            ep_stats[key] = stats.image_stats(np.stack(picks))
        row |= {"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0}
        for key, s in ep_stats.items():
            for k, v in s.items():
                row[f"stats/{key}/{k}"] = np.asarray(v).tolist()
        row |= {"success": summary.success, "source": summary.source,
                "robograsp/file": summary.path.name, "robograsp/target": summary.target}
        self.rows.append(row)
        self.ep_stats.append(ep_stats)
        self.frames += n

    def finish(self) -> dict[str, object]:
        if self.data_writer is not None:
            self.data_writer.close()
        for writer in self.videos.values():
            writer.close()
        feats = self.features
        for name, _, _ in self.plan.cameras:
            key = fields.camera_key(name)
            feats[key]["info"] = video_info(self.root / VIDEO_PATH.format(
                video_key=key, chunk_index=0, file_index=0))
            if feats[key]["info"]["video.codec"] != CANONICAL[self.cfg.codec]:
                raise ConfigError(f"{key}: PyAV wrote {feats[key]['info']['video.codec']!r}, "
                                  f"not {self.cfg.codec!r}")
        n_eps = len(self.rows)
        info = {
            "codebase_version": CODEBASE_VERSION,
            "robot_type": self.plan.episodes[0].robot,
            "total_episodes": n_eps,
            "total_frames": self.frames,
            "total_tasks": len(self.tasks),
            "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB,
            "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
            "fps": self.plan.fps,
            "splits": {"train": f"0:{n_eps}"},
            "data_path": DATA_PATH,
            "video_path": VIDEO_PATH if self.plan.cameras else None,
            "features": feats,
        }
        meta = self.root / "meta"
        meta.mkdir(parents=True, exist_ok=True)
        (meta / "info.json").write_text(json.dumps(info, indent=4) + "\n", encoding="utf-8")
        agg = {key: stats.aggregate([s[key] for s in self.ep_stats]) for key in self.ep_stats[0]}
        (meta / "stats.json").write_text(json.dumps(stats.to_json(agg), indent=4) + "\n",
                                         encoding="utf-8")
        pq.write_table(_tasks_table(self.tasks), meta / "tasks.parquet")
        episodes = meta / EPISODES_PATH.removeprefix("meta/").format(chunk_index=0, file_index=0)
        episodes.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.Table.from_pylist(self.rows), episodes, compression="snappy")
        (self.root / "README.md").write_text(_card(self.cfg.dataset_repo_id, info),
                                             encoding="utf-8")
        return info


def export_lerobot(cfg: LeRobotExportConfig, *, progress: bool = False) -> ExportResult:
    """Write the episodes under cfg.root as a LeRobotDataset v3.0 at cfg.out.

    Raises EpisodeError naming a bad or inconsistent episode file, ConfigError for bad
    options or an existing non-empty cfg.out. Nothing is left at cfg.out on failure.
    """
    out = Path(cfg.out)
    refuse_existing(out)
    plan = plan_export(Path(cfg.root), cfg.fps)
    with atomic_dir(out) as tmp:
        writer = _Writer(tmp, plan, cfg)
        for i, summary in enumerate(tqdm(plan.episodes, desc="export lerobot", unit="ep",
                                         disable=not progress)):
            with EpisodeReader(summary.path) as ep:
                writer.add(i, ep, summary)
        writer.finish()
    return ExportResult("lerobot", out, len(plan.episodes), writer.frames,
                        tuple(writer.tasks))
