"""`make soak` in half a minute: the soak script runs the real app under load, saves and
checks its episodes, and writes its figures (the 30-minute run is not in `make test`)."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import pytest

from tests.reliability import soak

pytestmark = pytest.mark.slow


def test_a_short_soak_records_every_episode_and_reports(tmp_path: Path,
                                                        tiny_detector: Path) -> None:
    out = tmp_path / "soak"
    argv = ["--minutes", "0.5", "--episode-seconds", "8", "--sample-seconds", "2",
            "--warmup-seconds", "6", "--detector", str(tiny_detector), "--task", "pick_goods",
            "--out", str(out)]
    # On its own thread, as `make soak` runs it: the browser tests' Playwright fixture keeps
    # an event loop running on this one, where asyncio.run refuses.
    codes: list[int] = []
    runner = threading.Thread(target=lambda: codes.append(soak.main(argv)))
    runner.start()
    runner.join()
    assert codes, "the soak raised (see the output above)"
    code = codes[0]
    result = json.loads((out / "soak.json").read_text())
    summary = result["summary"]
    assert code == 0, summary["failures"]
    # 30 s of 8 s episodes: three full ones and the short last one, all intact.
    assert summary["episodes_saved"] == 4 and summary["episodes_bad"] == 0, result["episodes"]
    assert summary["dropped_frames"] == 0 and summary["app_exit_code"] == 0
    # No frame lost (dropped, above) and no recording stalled. The rig's rate itself is
    # the machine's: on 2 cores it fell from 30 fps to 23 with a load average of 12 beside
    # it, and to 5-12 with two test suites beside it, so it is `make soak`'s figure (its
    # report plots it), not an assert here.
    episodes = result["episodes"]
    assert all(e["frames"] > 0 and e["max_gap_s"] < 2.0 for e in episodes), episodes
    # Together the episodes span the time the operator kept recording (start to save, from
    # the presses the client sent). Not each one its own 8 s: on a starved machine the app
    # has taken a key up to 3.5 s late (CI: 11.5, 10.8, 2.6, 0.4 s for 8, 8, 8, 1.4 s of
    # presses), which moves time from one episode to the next but loses none.
    toggles = result["toggles"]
    asked = sum(stop - start for start, stop in zip(toggles[::2], toggles[1::2]))
    assert len(toggles) == 8 and sum(e["seconds"] for e in episodes) > 0.8 * asked, (
        toggles, episodes)
    assert len(result["samples"]) >= 10 and summary["detector_hz_median"] > 0
    # The reference thread ran over the whole run, beside the app (its stalls are listed).
    reference = result["reference"]
    assert reference["wakeups"] > 0.8 * 30 * 200 and isinstance(reference["stalls"], list)
    assert (out / "soak.png").stat().st_size > 10_000
