"""A process that records episodes through EpisodeWriter as fast as it can.

    python -m tests.reliability.episode_worker OUT WORKER N [--collide] [--start-at T]

Writes N episodes (0: forever) of a few small steps into OUT, each tagged with root attrs
`worker` and `index`, and prints one JSON line per saved episode. `--collide` replaces the
writer's random name suffix by a counter (000000, 000001, ...), so two workers started
together try the very same file names in the same order and only exclusive creation keeps
them apart. `--start-at` waits until that wall-clock time (to start workers together).
A last line {"done": ..., "collisions": ...} counts names found taken.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

from robograsp.data import writer as writer_module
from robograsp.data.writer import EpisodeWriter
from tests.data.test_episode_roundtrip import make_cameras, make_meta, make_step

STEPS = 3


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("out", type=Path)
    p.add_argument("worker")
    p.add_argument("episodes", type=int)
    p.add_argument("--collide", action="store_true")
    p.add_argument("--start-at", type=float, default=None)
    args = p.parse_args()
    names = 0
    if args.collide:
        counter = itertools.count()

        def token_hex(nbytes: int = 3) -> str:
            nonlocal names
            names += 1
            return f"{next(counter):0{2 * nbytes}x}"
        writer_module.secrets.token_hex = token_hex  # type: ignore[assignment]
    cams = make_cameras()
    if args.start_at is not None:
        time.sleep(max(0.0, args.start_at - time.time()))
    index = 0
    while args.episodes == 0 or index < args.episodes:
        with EpisodeWriter(args.out, make_meta("pick_big"), cams) as w:
            for t in range(STEPS):
                w.add_step(**make_step(t, cams))  # type: ignore[arg-type]
            path = w.save(True, {"worker": args.worker, "index": index})
        print(json.dumps({"saved": str(path), "index": index}), flush=True)
        index += 1
    print(json.dumps({"done": index, "collisions": names - index if args.collide else None}),
          flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
