"""Which `robograsp` commands a job may run, and what each one writes where.

A job's command is a list of `robograsp` CLI arguments (without the program name). Only
the allow-listed subcommands are accepted; the arguments are parsed by the real
`robograsp` parser up front, so a typo fails at submission with argparse's own message
instead of minutes later in a log. Where a command would write to a default folder, the
job gets its own (`<jobs_dir>/<id>/...`), so its progress and results can be found. Every
option of the parsed command is then vetted (options.py): paths confined to the app's data
roots (confine.py), numbers bounded, unknown kinds of option refused.
"""

from __future__ import annotations

import argparse
import contextlib
import io
from dataclasses import dataclass, field
from pathlib import Path

from teleop_app.jobs.confine import DataRoots, PathRules
from teleop_app.jobs.errors import CommandNotAllowedError, JobError, UnknownJobError
from teleop_app.jobs.options import check_options

__all__ = ["ALLOWED", "CommandNotAllowedError", "JobCommand", "JobError", "UnknownJobError",
           "command_kind", "prepare"]

ALLOWED = ("train", "detector train", "detector label", "eval", "reproduce")
MAX_ARGS = 200
MAX_ARG_CHARS = 4096


@dataclass(frozen=True)
class JobCommand:
    """A validated command: `kind` is one of ALLOWED, `argv` the full argument list (with
    the job's own output paths and `--json` added), `outputs` the paths it will write."""

    kind: str
    argv: tuple[str, ...]
    outputs: dict[str, str | list[str]] = field(default_factory=dict)
    total: int | None = None  # steps (train), epochs (detector train), rollouts (eval)
    tasks: tuple[str, ...] = ()  # reproduce: the tasks it runs


def command_kind(argv: list[str] | tuple[str, ...]) -> str:
    """The allow-listed subcommand `argv` starts with; CommandNotAllowedError otherwise."""
    words = [a for a in argv[:2]]
    for n in (2, 1):
        kind = " ".join(words[:n])
        if kind in ALLOWED:
            return kind
    shown = (" ".join(words) if words and words[0] == "detector" else
             words[0] if words else "(empty)")
    raise CommandNotAllowedError(
        f"command {shown!r} is not allowed as a job; allowed: {', '.join(ALLOWED)}")


def _check_strings(argv: object) -> list[str]:
    if not isinstance(argv, list) or not all(isinstance(a, str) for a in argv):
        raise CommandNotAllowedError('"command" must be a list of strings (robograsp CLI '
                                     'arguments), e.g. ["train", "--policy", "dp", ...]')
    if len(argv) > MAX_ARGS or any(len(a) > MAX_ARG_CHARS or "\0" in a for a in argv):
        raise CommandNotAllowedError(f'"command": at most {MAX_ARGS} arguments of at most '
                                     f"{MAX_ARG_CHARS} characters, no NUL bytes")
    if any(a in ("-h", "--help") for a in argv):
        raise CommandNotAllowedError("--help is not a job; run `robograsp ... --help`")
    return list(argv)


def _parse(parser: argparse.ArgumentParser, argv: list[str]) -> argparse.Namespace:
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            return parser.parse_args(argv)
    except SystemExit:
        lines = [ln for ln in err.getvalue().strip().splitlines() if ln.strip()]
        reason = lines[-1] if lines else "invalid arguments"
        raise CommandNotAllowedError(f"robograsp {' '.join(argv[:2])}: {reason}") from None


def _has(argv: list[str], option: str) -> bool:
    return any(a == option or a.startswith(option + "=") for a in argv)


def prepare(argv: object, job_dir: Path, cwd: Path, roots: DataRoots) -> JobCommand:
    """Validate `argv` and add the job's output paths. `job_dir`: this job's folder;
    `cwd`: where the subprocess runs (relative paths in `argv` are relative to it);
    `roots`: the folders the job may touch (every path option is checked against them,
    every number bounded: options.py). CommandNotAllowedError names what is refused."""
    from robograsp.cli import build_parser

    args = _check_strings(argv)
    kind = command_kind(args)
    parser = build_parser()
    ns = _parse(parser, args)
    if kind == "train" and ns.out is None:
        args += ["--out", str(job_dir / "run")]
    elif kind == "detector train" and not _has(args, "--out"):
        args += ["--out", str(job_dir / "detector")]
    elif kind == "eval" and ns.out is None:
        args += ["--out", str(job_dir / "eval.json")]
    if kind != "reproduce" and not _has(args, "--json"):
        args.append("--json")
    # Vet what the subprocess will parse: the final argument list, defaults included
    # (abbreviations such as --ou and repeated options resolve as argparse resolves them).
    ns = _parse(parser, args)
    check_options(parser, kind, ns, PathRules(roots, cwd))
    return JobCommand(kind, tuple(args), *_outputs(kind, ns, cwd))


def _outputs(kind: str, ns: argparse.Namespace, cwd: Path
             ) -> tuple[dict[str, str | list[str]], int | None, tuple[str, ...]]:
    """(outputs, total, tasks) of a parsed command: the paths it writes, what progress
    counts to (steps, epochs, rollouts) and the tasks of a reproduce run."""
    def absolute(p: Path) -> str:
        return str(p if p.is_absolute() else (cwd / p))

    if kind == "train":
        run = Path(absolute(Path(ns.out)))
        return ({"run_dir": str(run), "checkpoint": str(run / "checkpoints" / "last.pt"),
                 "metrics": str(run / "metrics.jsonl"), "config": str(run / "config.json")},
                ns.steps, ())
    if kind == "detector train":
        run = Path(absolute(Path(ns.out)))
        return ({"run_dir": str(run), "weights": str(run / "weights" / "best.pt"),
                 "metrics": str(run / "results.csv")}, ns.epochs, ())
    if kind == "eval":
        out: dict[str, str | list[str]] = {"report": absolute(Path(ns.out))}
        if ns.video is not None:
            out["videos"] = absolute(Path(ns.video))
        return out, ns.episodes, ()
    if kind == "detector label":
        return {"episodes": absolute(Path(ns.dir))}, None, ()
    root = Path(absolute(Path(ns.out)))  # reproduce
    return ({"run_dir": str(root), "results": str(root / "results.md"),
             "charts": [str(root / "tsr.png"), str(root / "gsr.png")]}, None, tuple(ns.tasks))
