"""Feature statistics as LeRobot stores them (meta/stats.json, per-episode `stats/...`).

Per feature: min, max, mean, std, count and the quantiles q01, q10, q50, q90, q99
(LeRobot's DEFAULT_QUANTILES), each shaped like the feature ((1,) for scalars). Images are
per-channel over sampled frames, shaped (3, 1, 1), in [0, 1]; count is the number of frames
sampled. Frames are sampled and downsampled the way LeRobot's `compute_stats` does.
"""

from __future__ import annotations

import numpy as np

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)


def quantile_key(q: float) -> str:
    return f"q{int(q * 100):02d}"


def sample_indices(n: int) -> list[int]:
    """LeRobot's `sample_indices`: about n**0.75 frames, at least min(n, 100), at most 10k."""
    lo = min(100, n)
    k = max(lo, min(int(n ** 0.75), 10_000))
    return np.round(np.linspace(0, n - 1, k)).astype(int).tolist()


def downsample(img_chw: np.ndarray, target: int = 150, threshold: int = 300) -> np.ndarray:
    """LeRobot's `auto_downsample_height_width` on a (C, H, W) image."""
    _, h, w = img_chw.shape
    if max(w, h) < threshold:
        return img_chw
    f = int(w / target) if w > h else int(h / target)
    return img_chw[:, ::f, ::f]


def vector_stats(values: np.ndarray) -> dict[str, np.ndarray]:
    """Stats over rows of (N,) or (N, D) values; scalars keep shape (1,)."""
    raw = np.asarray(values)
    if raw.ndim == 1:
        raw = raw[:, None]
    x = raw.astype(np.float64)
    # min / max keep an integer feature's dtype (LeRobot writes them as int64 lists)
    out = {"min": raw.min(axis=0), "max": raw.max(axis=0), "mean": x.mean(axis=0),
           "std": x.std(axis=0), "count": np.array([len(x)])}
    for q in QUANTILES:
        out[quantile_key(q)] = np.quantile(x, q, axis=0)
    return out


def image_stats(frames_chw: np.ndarray) -> dict[str, np.ndarray]:
    """Per-channel stats of (N, 3, h, w) uint8 frames, shaped (3, 1, 1), scaled to [0, 1]."""
    x = np.asarray(frames_chw, dtype=np.float64) / 255.0
    n, c = x.shape[:2]
    flat = x.transpose(1, 0, 2, 3).reshape(c, -1)
    out = {"min": flat.min(axis=1), "max": flat.max(axis=1), "mean": flat.mean(axis=1),
           "std": flat.std(axis=1)}
    for q in QUANTILES:
        out[quantile_key(q)] = np.quantile(flat, q, axis=1)
    shaped = {k: v.reshape(c, 1, 1) for k, v in out.items()}
    shaped["count"] = np.array([n])
    return shaped


def to_json(stats: dict[str, dict[str, np.ndarray]]) -> dict[str, dict[str, list]]:
    return {key: {k: np.asarray(v).tolist() for k, v in s.items()} for key, s in stats.items()}


def aggregate(per_episode: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Combine per-episode stats of one feature the way LeRobot's `aggregate_feature_stats`
    does: exact min, max, count-weighted mean and pooled std; quantiles count-weighted."""
    counts = np.stack([s["count"] for s in per_episode]).astype(np.float64)  # (E, 1)
    means = np.stack([s["mean"] for s in per_episode])
    while counts.ndim < means.ndim:
        counts = counts[..., None]
    total = counts.sum(axis=0)
    mean = (means * counts).sum(axis=0) / total
    var = ((np.stack([s["std"] for s in per_episode]) ** 2 + (means - mean) ** 2)
           * counts).sum(axis=0) / total
    out = {"min": np.min(np.stack([s["min"] for s in per_episode]), axis=0),
           "max": np.max(np.stack([s["max"] for s in per_episode]), axis=0),
           "mean": mean, "std": np.sqrt(var),
           "count": np.sum([s["count"] for s in per_episode], axis=0)}
    for q in QUANTILES:
        k = quantile_key(q)
        out[k] = (np.stack([s[k] for s in per_episode]) * counts).sum(axis=0) / total
    return out
