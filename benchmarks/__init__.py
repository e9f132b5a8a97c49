"""Benchmarks of the twin, the recorder, the IK and the scripted experts (`make bench`).

`python -m benchmarks.run [--quick]` prints one markdown table per benchmark and writes the
raw numbers to benchmarks/results.json; `python -m benchmarks.render_tasks` draws
docs/images/<task>.png. docs/benchmarks.md reports a full run.
"""
