"""`robograsp detector train`: YOLO11 on an exported dataset, offline, then held-out mAP.

Random init from the model YAML unless `weights` points at a local checkpoint. On 400
training frames per task the defaults reach held-out mAP50 0.995 (PickBig), 0.987 (PickCup)
and 0.995 (PickGoods) in about 16 to 26 min on 2 CPU cores (docs/benchmarks.md,
"Grasp detector training"; benchmarks/results_detector_training.json).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from robograsp.detection.offline import load_yolo, ultralytics_yolo
from robograsp.errors import ConfigError


@dataclass(frozen=True)
class DetectorTrainConfig:
    """data: data.yaml from `detector export`; model: an Ultralytics model YAML (built
    from scratch) such as yolo11n.yaml or yolo11m.yaml, for a dataset exported with `--obb`
    its oriented-box version (yolo11n.yaml -> yolo11n-obb.yaml; `model` then names it);
    weights: a local .pt to start from (an OBB checkpoint for an OBB dataset).
    fliplr: horizontal-flip probability, 0 by default (Ultralytics: 0.5): a grasp box can
    mark one side of a symmetric object (the plastic cup's wall on its -y side), and a
    mirrored frame puts that box on the other side, a label the fixed camera never sees."""

    data: Path
    out: Path = Path("runs/detector")
    model: str = "yolo11n.yaml"
    weights: Path | None = None
    epochs: int = 25
    imgsz: int = 320
    batch: int = 16
    device: str = "cpu"
    seed: int = 0
    mosaic: float = 0.5
    fliplr: float = 0.0
    patience: int = 15
    oriented: bool = field(default=False, init=False)  # from data.yaml's `boxes: obb`

    def __post_init__(self) -> None:
        data = Path(self.data)
        if data.is_dir():
            data = data / "data.yaml"
        if not data.is_file():
            raise ConfigError(f"--data: no dataset YAML at {data} (run `robograsp detector "
                              "export` first)")
        spec = yaml.safe_load(data.read_text()) or {}
        if not isinstance(spec, dict):
            raise ConfigError(f"--data: {data} is not a dataset YAML (a mapping)")
        if "download" in spec:
            # Ultralytics runs a data.yaml's `download` entry (exec() or a shell command)
            # when a split is missing: a dataset file must never be a program.
            raise ConfigError(f"--data: {data} has a 'download' entry, which Ultralytics "
                              "would run as code; datasets come from `robograsp detector "
                              "export` (keys: path, train, val, names)")
        root = _dataset_root(data, spec)
        for split in ("train", "val"):
            images = root / str(spec.get(split, f"images/{split}"))
            if not images.is_dir() or not any(images.iterdir()):
                raise ConfigError(f"{data}: the {split} split ({images}) has no images")
        if self.weights is None and not self.model.endswith(".yaml"):
            raise ConfigError(f"--model must be a model YAML (e.g. yolo11n.yaml), got "
                              f"{self.model!r}; pass a local checkpoint with --weights")
        oriented = spec.get("boxes") == "obb"
        if oriented and not self.model.endswith("-obb.yaml"):
            object.__setattr__(self, "model", self.model.removesuffix(".yaml") + "-obb.yaml")
        elif not oriented and self.model.endswith("-obb.yaml"):
            raise ConfigError(f"--model {self.model} predicts oriented boxes, but {data} has "
                              "axis-aligned labels; export with `detector export --obb`")
        object.__setattr__(self, "oriented", oriented)
        if self.weights is not None and not Path(self.weights).is_file():
            raise ConfigError(f"--weights: file not found: {self.weights}")
        if self.epochs < 1 or self.imgsz < 32 or self.imgsz % 32:
            raise ConfigError(f"--epochs must be >= 1 and --imgsz a multiple of 32 (>= 32); "
                              f"got {self.epochs}, {self.imgsz}")
        object.__setattr__(self, "data", data)


@dataclass(frozen=True)
class DetectorTrainResult:
    map50: float
    map50_95: float
    epochs: int
    weights: Path
    seconds: float

    def to_json(self) -> dict[str, object]:
        return {"map50": self.map50, "map50_95": self.map50_95, "epochs": self.epochs,
                "weights": str(self.weights), "seconds": round(self.seconds, 1)}


def _dataset_root(data: Path, spec: dict) -> Path:
    return Path(spec.get("path", data.parent))


def _drop_label_caches(data: Path) -> None:
    """Delete Ultralytics' `*.cache` label caches under the dataset: it reads them with
    np.load(allow_pickle=True), so a cache it did not write itself (a downloaded dataset)
    could run code. It rebuilds them from the label files in seconds."""
    root = _dataset_root(data, yaml.safe_load(data.read_text()) or {})
    if root.is_dir():
        for cache in root.rglob("*.cache"):
            cache.unlink(missing_ok=True)


def train_detector(cfg: DetectorTrainConfig, verbose: bool = True) -> DetectorTrainResult:
    """Train, then validate best.pt. `cfg.weights` (and best.pt) load through the safe
    loader (load_yolo): a file that would run code raises UnsafeWeightsError unread."""
    task = "obb" if cfg.oriented else "detect"
    if cfg.weights is not None:
        model = load_yolo(cfg.weights, "--weights")
        if model.task != task:
            raise ConfigError(f"--weights {cfg.weights} is a {model.task!r} model, but "
                              f"{cfg.data} needs a {task!r} one")
    else:
        model = ultralytics_yolo()(cfg.model, task=task)
    _drop_label_caches(cfg.data)
    start = time.monotonic()
    cfg.out.mkdir(parents=True, exist_ok=True)
    model.train(
        data=str(cfg.data), epochs=cfg.epochs, imgsz=cfg.imgsz, batch=cfg.batch,
        device=cfg.device, workers=0, amp=False, plots=False, seed=cfg.seed,
        project=str(cfg.out.resolve().parent), name=cfg.out.name, exist_ok=True,
        mosaic=cfg.mosaic, fliplr=cfg.fliplr, patience=cfg.patience, verbose=verbose,
        pretrained=False, warmup_epochs=1.0, close_mosaic=max(1, cfg.epochs // 4),
    )
    best = cfg.out / "weights" / "best.pt"
    if not best.is_file():
        raise ConfigError(f"training finished without {best}")
    metrics = load_yolo(best, "trained weights").val(
        data=str(cfg.data), imgsz=cfg.imgsz, device=cfg.device, plots=False,
        verbose=False, workers=0, split="val", project=str(cfg.out.resolve().parent),
        name=f"{cfg.out.name}_val", exist_ok=True)
    return DetectorTrainResult(float(metrics.box.map50), float(metrics.box.map), cfg.epochs,
                               best, time.monotonic() - start)
