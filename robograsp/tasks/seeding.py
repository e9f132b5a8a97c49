"""Which random stream a scene is drawn from: demonstrations and evaluation never share one.

A placement (layout index and position jitter) is drawn from a generator seeded with
(stream, seed, episode index). Every demonstration source (`robograsp collect`, the app's
twin, the twin as an arm node) draws from the `demo` stream and `robograsp eval` from the
`eval` stream (seen layouts) or the `held-out` stream (TaskSpec.held_out), so no seed a user picks on either side can make an evaluation rollout meet
a demonstration's exact scene (tests/evaluation/test_placement_streams.py). Before, both
drew from (seed, i) and `reproduce` collected with seeds that its evaluation also used.
"""

from __future__ import annotations

import numpy as np

from robograsp.errors import ConfigError

# Arbitrary distinct tags; changing one re-draws every scene of that stream.
STREAMS = {"demo": 0xDE30, "eval": 0xE7A1, "held-out": 0x4E1D}


def placement_rng(stream: str, seed: int, episode: int) -> np.random.Generator:
    """The generator of one episode's scene in `stream` ("demo", "eval" or "held-out")."""
    if stream not in STREAMS:
        raise ConfigError(f"placement stream {stream!r}: expected one of {sorted(STREAMS)}")
    if seed < 0 or episode < 0:
        raise ConfigError(f"seed and episode index must be >= 0, got {seed}, {episode}")
    return np.random.default_rng([STREAMS[stream], seed, episode])
