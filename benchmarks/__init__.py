"""Benchmarks of the twin, the recorder, the IK, the scripted experts, the grasp detector and
teleoperation (`make bench`).

`python -m benchmarks.run [--quick]` drives the modules bench_render, bench_record, bench_ik,
bench_physics, bench_expert and bench_detector (shared helpers in benchmarks.common), prints
one markdown table per benchmark and writes the raw numbers to benchmarks/results.json;
`python -m benchmarks.teleop` measures the teleop app; `python -m benchmarks.render_tasks`
draws docs/images/<task>.png. docs/benchmarks.md reports a full run.
"""
