"""Motion safety as properties (hypothesis): whatever a teleop source asks for, the commanded
EE stays in the workspace box, moves at most max_speed * dt per tick, holds when the stream
is older than stale_after (200 ms), and a jump beyond jump_threshold is held, not followed.
(tests/teleop_app/test_safety.py has the example-based cases.)"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robograsp.geometry import Pose
from teleop_app.teleop.safety import SafetyConfig, SafetyFilter

CFG = SafetyConfig()
LO, HI = np.array(CFG.workspace_min), np.array(CFG.workspace_max)
EPS = 1e-9

coordinate = st.floats(-2.0, 2.0, allow_nan=False)
special = st.sampled_from([np.nan, np.inf, -np.inf, 1e308, -1e308])
tick = st.fixed_dictionaries({
    # a small move, a big one, or an absolute position anywhere (including far outside)
    "kind": st.sampled_from(["small", "small", "small", "jump", "absolute", "bad"]),
    "vec": st.tuples(coordinate, coordinate, coordinate),
    "scale": st.floats(0.0, 0.3),
    "bad": special,
    "dt": st.floats(0.001, 0.02),
    "age": st.one_of(st.just(0.0), st.floats(0.0, 0.5)),
})


@pytest.mark.filterwarnings("ignore:overflow:RuntimeWarning")  # |1e308| in the norm
@settings(max_examples=150, deadline=None)
@given(start=st.tuples(coordinate, coordinate, coordinate),
       ticks=st.lists(tick, min_size=1, max_size=60))
def test_commanded_target_obeys_every_limit(start: tuple[float, float, float],
                                            ticks: list[dict]) -> None:
    f = SafetyFilter(CFG, Pose.make(np.array(start)))
    assert np.all(f.commanded.pos >= LO - EPS) and np.all(f.commanded.pos <= HI + EPS)
    for t in ticks:
        prev = f.commanded.pos.copy()
        vec = np.asarray(t["vec"])
        if t["kind"] == "small":
            desired = prev + vec * t["scale"] * 0.01
        elif t["kind"] == "jump":
            direction = vec / (np.linalg.norm(vec) or 1.0)
            desired = prev + direction * (CFG.jump_threshold + 0.01 + t["scale"])
        elif t["kind"] == "absolute":
            desired = vec
        else:
            desired = prev.copy()
            desired[int(abs(vec[0]) * 10) % 3] = t["bad"]
        jumps, invalid = f.stats.rejected_jumps, f.stats.rejected_invalid
        out = f.step(Pose(desired, np.array([0.0, 1.0, 0.0, 0.0])), t["dt"], age=t["age"])
        assert np.all(np.isfinite(out.pos))
        assert np.all(out.pos >= LO - EPS) and np.all(out.pos <= HI + EPS), out.pos
        assert np.linalg.norm(out.pos - prev) <= CFG.max_speed * t["dt"] + EPS
        if t["age"] > CFG.stale_after:  # a silent stream: hold
            np.testing.assert_array_equal(out.pos, prev)
            assert f.stats.state == "stale"
            continue
        if not np.all(np.isfinite(desired)):
            np.testing.assert_array_equal(out.pos, prev)
            assert f.stats.rejected_invalid == invalid + 1
        elif np.linalg.norm(desired - prev) > CFG.jump_threshold:  # rejected, not followed
            np.testing.assert_array_equal(out.pos, prev)
            assert f.stats.rejected_jumps == jumps + 1


@settings(max_examples=50, deadline=None)
@given(age=st.floats(CFG.stale_after + 1e-6, 60.0), n=st.integers(1, 50))
def test_a_stream_older_than_200_ms_never_moves_the_target(age: float, n: int) -> None:
    f = SafetyFilter(CFG, Pose.make(np.array([0.5, 0.0, 0.3])))
    held = f.commanded.pos.copy()
    for k in range(n):
        f.step(Pose.make(held + [0.001 * (k + 1), 0.0, 0.0]), 0.005, age=age)
    np.testing.assert_array_equal(f.commanded.pos, held)
    assert f.stats.stale_holds == n
