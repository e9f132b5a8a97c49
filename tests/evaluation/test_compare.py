"""`robograsp compare`: two eval reports side by side, paired by placement when they met
the same ones (McNemar), pooled otherwise (Fisher); bad reports refused by name."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from robograsp.errors import ConfigError
from robograsp.evaluation.compare import ALL, Report, compare, format_table
from robograsp.evaluation.stats import mcnemar_exact

REPO = Path(__file__).resolve().parents[2]


def test_mcnemar_exact_is_the_two_sided_binomial_test_of_the_discordant_pairs() -> None:
    # The two figures docs/results/variants/README.md computed by hand (guidance on/off,
    # RoboGrasp + angle against DP), and R's binom.test(k, n)$p.value for the rest.
    assert mcnemar_exact(12, 6) == pytest.approx(2 * 31180 / 2 ** 18)  # 0.238
    assert mcnemar_exact(5, 9) == pytest.approx(2 * 3473 / 2 ** 14)  # 0.424
    assert mcnemar_exact(0, 6) == pytest.approx(2 / 64)
    assert mcnemar_exact(6, 0) == mcnemar_exact(0, 6)
    assert mcnemar_exact(3, 3) == 1.0 and mcnemar_exact(0, 0) == 1.0
    assert mcnemar_exact(0, 10) == pytest.approx(2 / 1024)
    with pytest.raises(ValueError):
        mcnemar_exact(-1, 2)


def _report(path: Path, outcomes: list[bool], seed: int = 1000, task: str = "pick_cup",
            targets: tuple[str, ...] = ("grey_mug", "green_mug")) -> Path:
    """A report as `robograsp eval --out` writes it (the fields compare reads)."""
    rollouts = [{"index": i, "target": targets[i % len(targets)], "placement": i % 4,
                 "split": "held-out", "positions": {"grey_mug": [0.5 + 0.01 * i + seed, 0.0]},
                 "success": ok, "attempts": 1} for i, ok in enumerate(outcomes)]
    path.write_text(json.dumps({"checkpoint": "run", "policy": "robograsp", "task": task,
                                "seed": seed, "placements": "held-out", "tsr": 0.0,
                                "rollouts": rollouts}))
    return path


def test_the_same_placements_are_paired_and_counted_per_target(tmp_path: Path) -> None:
    # 12 rollouts: A wins 6 that B loses, B wins 1 that A loses, both win 2, both lose 3.
    a = [True] * 6 + [False] + [True] * 2 + [False] * 3
    b = [False] * 6 + [True] + [True] * 2 + [False] * 3
    c = compare(Report.load(_report(tmp_path / "a.json", a)),
                Report.load(_report(tmp_path / "b.json", b)))
    assert c.paired
    pooled = next(r for r in c.rows if r.target == ALL)
    assert (pooled.a, pooled.a_n, pooled.b, pooled.b_n) == (8, 12, 3, 12)
    assert (pooled.both, pooled.only_a, pooled.only_b, pooled.neither) == (2, 6, 1, 3)
    grey = next(r for r in c.rows if r.target == "grey_mug")  # rollouts 0, 2, 4, ...
    assert (grey.a, grey.a_n, grey.b, grey.only_a, grey.only_b) == (4, 6, 2, 3, 1)
    data = c.to_json()
    row = data["rows"][-1]
    assert row["paired"]["mcnemar_p"] == pytest.approx(mcnemar_exact(6, 1))
    assert row["a"]["tsr_ci95"][0] < row["a"]["tsr"] < row["a"]["tsr_ci95"][1]
    table = format_table(c)
    assert "McNemar p" in table and "8/12, 66.7 %" in table and "3/12, 25.0 %" in table


def test_other_placements_are_compared_on_pooled_rates_only(tmp_path: Path) -> None:
    c = compare(Report.load(_report(tmp_path / "a.json", [True, False], seed=1000)),
                Report.load(_report(tmp_path / "b.json", [True, True], seed=1001)))
    assert not c.paired and "another placement" in c.unpaired_why
    assert "McNemar" not in format_table(c) and "not paired" in format_table(c)
    shorter = compare(Report.load(tmp_path / "a.json"),
                      Report.load(_report(tmp_path / "c.json", [True])))
    assert not shorter.paired and "2 rollouts against 1" in shorter.unpaired_why
    with pytest.raises(ConfigError, match="task 'pick_cup' and .* is 'pick_big'"):
        compare(Report.load(tmp_path / "a.json"),
                Report.load(_report(tmp_path / "d.json", [True], task="pick_big",
                                    targets=("big_block",))))


def test_pairs_of_several_training_seeds_pool_and_stay_paired_within_themselves(
        tmp_path: Path) -> None:
    """`--and A2 B2`: seed 1's reports (their own placements) pool with seed 0's into the
    same rows, and McNemar counts the discordant rollouts of both pairs."""
    a0 = _report(tmp_path / "a0.json", [True, True, False, False], seed=1000)
    b0 = _report(tmp_path / "b0.json", [False, True, False, True], seed=1000)
    a1 = _report(tmp_path / "a1.json", [True, True, True, False], seed=1001)
    b1 = _report(tmp_path / "b1.json", [False, False, True, False], seed=1001)
    c = compare(Report.load(a0), Report.load(b0), [(Report.load(a1), Report.load(b1))])
    assert c.paired  # each pair met its own placements; seed 0 and seed 1 differ
    pooled = next(r for r in c.rows if r.target == ALL)
    assert (pooled.a, pooled.a_n, pooled.b, pooled.b_n) == (5, 8, 3, 8)
    assert (pooled.both, pooled.only_a, pooled.only_b, pooled.neither) == (2, 3, 1, 2)
    assert c.to_json()["rows"][-1]["paired"]["mcnemar_p"] == pytest.approx(
        mcnemar_exact(3, 1))
    assert c.to_json()["a"] == [str(a0), str(a1)]
    assert "2 pairs pooled" in format_table(c) and "5/8, 62.5 %" in format_table(c)
    # One pair of other placements makes the pooled comparison unpaired, and says which.
    other = _report(tmp_path / "b2.json", [True, True, True, True], seed=1002)
    mixed = compare(Report.load(a0), Report.load(b0), [(Report.load(a1), Report.load(other))])
    assert not mixed.paired and mixed.unpaired_why.startswith("pair 2: rollout 0")
    # Two seeds of one model against themselves would be paired with the wrong placements:
    # comparing across seeds is unpaired (Fisher only), whatever the pairing.
    crossed = compare(Report.load(a0), Report.load(b1), [(Report.load(a1), Report.load(b0))])
    assert not crossed.paired


@pytest.mark.parametrize("content, message", [
    ("{not json", "not an eval report"),
    ("[1, 2]", "not an eval report"),
    (json.dumps({"task": "pick_cup", "placements": "seen", "seed": 0}), "'rollouts' missing"),
    (json.dumps({"task": "pick_cup", "placements": "seen", "seed": "0", "rollouts": []}),
     "'seed' missing or not a int"),
    (json.dumps({"task": "pick_cup", "placements": "seen", "seed": 0,
                 "rollouts": [{"target": "grey_mug", "success": "yes"}]}), r"rollouts\[0\]"),
])
def test_a_bad_report_is_refused_naming_the_file(tmp_path: Path, content: str,
                                                  message: str) -> None:
    path = tmp_path / "bad.json"
    path.write_text(content)
    with pytest.raises(ConfigError, match=message) as err:
        Report.load(path)
    assert str(path) in str(err.value)


def test_the_command_prints_the_table_or_json_and_exits_2_on_a_bad_file(
        tmp_path: Path) -> None:
    a = _report(tmp_path / "a.json", [True, False, True, True])
    b = _report(tmp_path / "b.json", [False, False, True, False])

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "robograsp.cli", "compare", *args],
                              capture_output=True, text=True, timeout=120,
                              env={**os.environ, "PYTHONPATH": str(REPO)})

    table = run(str(a), str(b))
    assert table.returncode == 0, table.stderr
    assert "| **all** | 3/4, 75.0 %" in table.stdout and "McNemar p" in table.stdout
    data = json.loads(run(str(a), str(b), "--json").stdout)
    assert data["paired"] and data["rows"][-1]["paired"]["only_a"] == 2
    a2 = _report(tmp_path / "a2.json", [True, True], seed=1001)
    b2 = _report(tmp_path / "b2.json", [True, False], seed=1001)
    pooled = json.loads(run(str(a), str(b), "--and", str(a2), str(b2), "--json").stdout)
    assert pooled["paired"] and pooled["rows"][-1]["a"]["successes"] == 5, pooled
    assert pooled["b"] == [str(b), str(b2)]
    missing = run(str(a), str(tmp_path / "nope.json"))
    assert missing.returncode == 2 and "nope.json: no such eval report" in missing.stderr
