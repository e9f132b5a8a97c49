"""`robograsp compare A.json B.json [--and A2.json B2.json ...]`: evaluation reports of
one task, side by side.

Each rate with its Wilson 95 % interval; Fisher's exact test on the pooled rates; and, when
both reports met the same placements (the same `--task`, `--placements`, `--seed` and
rollout count: what `robograsp reproduce` gives DP and RoboGrasp of one training seed),
McNemar's exact test on the rollouts paired by placement, which sees what the pooled rates
hide: a model that wins where the other loses. More pairs (`--and`: the next training
seed's two reports, each pair on its own placements) pool into the same rows; the pairs
stay paired within themselves, so McNemar counts every pair's discordant rollouts. No
torch here: it reads JSON only.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from robograsp.errors import ConfigError
from robograsp.evaluation.stats import fisher_exact, mcnemar_exact, wilson

ALL = "all"


@dataclass(frozen=True)
class Report:
    """The parts of an eval report (`robograsp eval --out`) a comparison reads."""

    path: Path
    task: str
    placements: str
    seed: int
    rollouts: tuple[dict[str, Any], ...]

    @classmethod
    def load(cls, path: str | Path) -> Report:
        p = Path(path)
        try:
            data = json.loads(p.read_text())
        except FileNotFoundError:
            raise ConfigError(f"{p}: no such eval report") from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ConfigError(f"{p}: not an eval report ({exc})") from None
        if not isinstance(data, dict):
            raise ConfigError(f"{p}: not an eval report (a JSON object from "
                              "`robograsp eval --out`)")
        for key, kind in (("task", str), ("placements", str), ("seed", int),
                          ("rollouts", list)):
            if not isinstance(data.get(key), kind) or isinstance(data.get(key), bool):
                raise ConfigError(f"{p}: field {key!r} missing or not a {kind.__name__}")
        for i, r in enumerate(data["rollouts"]):
            if (not isinstance(r, dict) or not isinstance(r.get("target"), str)
                    or not isinstance(r.get("success"), bool)):
                raise ConfigError(f"{p}: rollouts[{i}] needs a 'target' (text) and a "
                                  "'success' (true/false)")
        return cls(p, data["task"], data["placements"], data["seed"], tuple(data["rollouts"]))


@dataclass
class Row:
    """One target (or ALL): A's and B's successes of n, and the paired counts."""

    target: str
    a: int = 0
    a_n: int = 0
    b: int = 0
    b_n: int = 0
    only_a: int = 0
    only_b: int = 0
    both: int = 0
    neither: int = 0

    def to_json(self, paired: bool) -> dict[str, Any]:
        out: dict[str, Any] = {"target": self.target}
        for side, k, n in (("a", self.a, self.a_n), ("b", self.b, self.b_n)):
            lo, hi = wilson(k, n)
            out[side] = {"successes": k, "rollouts": n,
                         "tsr": 100 * k / n if n else 0.0,
                         "tsr_ci95": [100 * lo, 100 * hi]}
        out["fisher_p"] = fisher_exact(self.a, self.a_n, self.b, self.b_n)
        if paired:
            out["paired"] = {"both": self.both, "only_a": self.only_a, "only_b": self.only_b,
                             "neither": self.neither,
                             "mcnemar_p": mcnemar_exact(self.only_a, self.only_b)}
        return out


@dataclass
class Comparison:
    """pairs: (A, B) reports, one pair per training seed; rows pool all of them."""

    pairs: list[tuple[Report, Report]]
    rows: list[Row] = field(default_factory=list)
    unpaired_why: str = ""  # empty: each pair's two reports met the same placements

    @property
    def a(self) -> Report:
        return self.pairs[0][0]

    @property
    def b(self) -> Report:
        return self.pairs[0][1]

    @property
    def paired(self) -> bool:
        return not self.unpaired_why

    def to_json(self) -> dict[str, Any]:
        return {"a": [str(a.path) for a, _ in self.pairs],
                "b": [str(b.path) for _, b in self.pairs], "task": self.a.task,
                "placements": _placements(self.pairs), "paired": self.paired,
                "unpaired_why": self.unpaired_why or None,
                "rows": [r.to_json(self.paired) for r in self.rows]}


def _placement(r: dict[str, Any]) -> tuple[Any, ...]:
    return (r.get("index"), r["target"], json.dumps(r.get("positions"), sort_keys=True),
            json.dumps(r.get("yaws"), sort_keys=True))


def _placements(pairs: list[tuple[Report, Report]]) -> str:
    return "/".join(dict.fromkeys(r.placements for pair in pairs for r in pair))


def _unpaired_why(a: Report, b: Report) -> str:
    if len(a.rollouts) != len(b.rollouts):
        return f"{len(a.rollouts)} rollouts against {len(b.rollouts)}"
    differ = next((i for i, (x, y) in enumerate(zip(a.rollouts, b.rollouts))
                   if _placement(x) != _placement(y)), None)
    if differ is not None:
        return (f"rollout {differ} met another placement (placements "
                f"{a.placements}/{b.placements}, seeds {a.seed}/{b.seed})")
    return ""


def compare(a: Report, b: Report, more: Sequence[tuple[Report, Report]] = ()) -> Comparison:
    """A against B, pooled with the `more` pairs (A2, B2), ... when given."""
    pairs = [(a, b), *more]
    for x, y in pairs:
        for r in (x, y):
            if r.task != a.task:
                raise ConfigError(f"{a.path} is task {a.task!r} and {r.path} is "
                                  f"{r.task!r}: compare reports of one task")
    out = Comparison(pairs)
    whys = [(k, why) for k, (x, y) in enumerate(pairs) if (why := _unpaired_why(x, y))]
    if whys:
        out.unpaired_why = "; ".join(why if len(pairs) == 1 else f"pair {k + 1}: {why}"
                                     for k, why in whys)
    rows: dict[str, Row] = {}
    every = [r for x, y in pairs for r in (*x.rollouts, *y.rollouts)]
    for name in (*dict.fromkeys(r["target"] for r in every), ALL):
        rows[name] = Row(name)
    for x, y in pairs:
        for side, report in (("a", x), ("b", y)):
            for r in report.rollouts:
                for row in (rows[r["target"]], rows[ALL]):
                    setattr(row, f"{side}_n", getattr(row, f"{side}_n") + 1)
                    setattr(row, side, getattr(row, side) + int(r["success"]))
    if out.paired:
        for x, y in pairs:
            for rx, ry in zip(x.rollouts, y.rollouts):
                key = {(True, True): "both", (True, False): "only_a",
                       (False, True): "only_b",
                       (False, False): "neither"}[(rx["success"], ry["success"])]
                for row in (rows[rx["target"]], rows[ALL]):
                    setattr(row, key, getattr(row, key) + 1)
    out.rows = list(rows.values())
    return out


def _rate(k: int, n: int) -> str:
    lo, hi = wilson(k, n)
    return f"{k}/{n}, {100 * k / n if n else 0:.1f} % ({100 * lo:.0f}–{100 * hi:.0f})"


def format_table(c: Comparison) -> str:
    """Markdown: a row per target and one pooled, each rate with its Wilson interval."""
    a = ", ".join(str(x.path) for x, _ in c.pairs)
    b = ", ".join(str(y.path) for _, y in c.pairs)
    head = f"A: {a}\nB: {b}\ntask {c.a.task}, placements {_placements(c.pairs)}"
    if len(c.pairs) > 1:
        head += f"; {len(c.pairs)} pairs pooled"
    if c.paired:
        head += "; the same placements, paired by rollout"
        cols = "| target | A TSR | B TSR | Fisher p | both | A only | B only | neither | McNemar p |"
        rule = "|---|---|---|---:|---:|---:|---:|---:|---:|"
    else:
        head += f"; not paired ({c.unpaired_why}): Fisher on the pooled rates only"
        cols, rule = "| target | A TSR | B TSR | Fisher p |", "|---|---|---|---:|"
    lines = [head, "", cols, rule]
    for r in c.rows:
        cells = [r.target if r.target != ALL else "**all**", _rate(r.a, r.a_n),
                 _rate(r.b, r.b_n), f"{fisher_exact(r.a, r.a_n, r.b, r.b_n):.3g}"]
        if c.paired:
            cells += [str(r.both), str(r.only_a), str(r.only_b), str(r.neither),
                      f"{mcnemar_exact(r.only_a, r.only_b):.3g}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
