"""Every option of an allow-listed command, vetted from the parsed namespace.

Each argparse action of the job's subcommand is one of:

- a flag or a closed choice (`--policy`, `--task`): argparse has checked it already;
- a path (`type=Path`): PATHS gives its role, and confine.PathRules checks it (inside the
  data roots, nothing overwritten); a path option missing from PATHS is refused;
- a number: bounded by NUMBERS, the ones that start processes or threads by the machine's
  cores (`os.cpu_count()`); a number missing from NUMBERS is refused;
- free text: only the names in TEXT, each matched against a pattern (`--model` may also be
  a path, then checked as one); any other text option is refused.

So an option added to `robograsp` later fails closed here until it is classified.
"""

from __future__ import annotations

import argparse
import os
import re
from pathlib import Path

from teleop_app.jobs.confine import PathRules
from teleop_app.jobs.errors import CommandNotAllowedError

CORES = "cores"  # an upper bound of os.cpu_count()

# (command, dest) -> the PathRules method that checks it.
PATHS: dict[tuple[str, str], str] = {
    ("train", "data"): "read",
    ("train", "out"): "out_dir",
    ("train", "backbone_weights"): "read",
    ("detector train", "data"): "dataset",
    ("detector train", "out"): "out_dir",
    ("detector train", "weights"): "read",
    ("detector label", "dir"): "episodes",
    ("detector label", "weights"): "read",
    ("eval", "checkpoint"): "read",
    ("eval", "detector"): "read",
    ("eval", "video"): "out_dir",
    ("eval", "out"): "out_file",
    ("reproduce", "out"): "reproduce_out",
}

# dest -> inclusive (low, high); high CORES means os.cpu_count().
NUMBERS: dict[str, tuple[float, float | str]] = {
    "parallel": (1, CORES),  # reproduce: train / eval subprocesses at once
    "threads": (1, CORES),  # train: torch CPU threads
    "steps": (1, 10_000_000),
    "policy_steps": (1, 10_000_000),  # reproduce: training steps of each policy
    "checkpoint_every": (1, 10_000_000),
    "batch_size": (1, 4096),
    "batch": (1, 1024),  # detector train / label
    "epochs": (1, 10_000),
    "imgsz": (32, 2048),
    "episodes": (1, 100_000),
    "inference_steps": (1, 1000),
    "action_steps": (1, 1000),
    "box_guidance": (0.0, 20.0),  # eval, reproduce: classifier-free guidance weight on the box
    "seed": (0, 2**32 - 1),
    "lr": (0.0, 1.0),
    "max_seconds": (0.1, 3600.0),
}

NAME = r"[A-Za-z0-9_.-]{1,64}"
TEXT: dict[str, str] = {
    "device": r"cpu|mps|cuda(:\d{1,2})?|\d{1,2}(,\d{1,2})*",
    "target": NAME,
    "camera": NAME,
    "model": NAME + r"\.ya?ml",  # an Ultralytics model YAML by name; otherwise a path
}


def subparser(parser: argparse.ArgumentParser, kind: str) -> argparse.ArgumentParser:
    """The parser of subcommand `kind` ("detector train": two levels down)."""
    for word in kind.split():
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        parser = sub.choices[word]
    return parser


def check_options(parser: argparse.ArgumentParser, kind: str, ns: argparse.Namespace,
                  rules: PathRules) -> None:
    """Vet every value `ns` holds for subcommand `kind`; CommandNotAllowedError (or its
    JobPathError) names the first option at fault."""
    for action in subparser(parser, kind)._actions:
        value = getattr(ns, action.dest, None)
        if value is None or isinstance(action, argparse._HelpAction):
            continue
        name = f"{kind} {_option_name(action)}"
        if action.type is Path:
            role = PATHS.get((kind, action.dest))
            if role is None:
                raise CommandNotAllowedError(f"{name}: a path option jobs do not vet yet; "
                                             "run it from a shell")
            for item in value if isinstance(value, list) else [value]:
                getattr(rules, role)(name, Path(item))
        elif action.nargs == 0 or action.choices is not None:
            continue  # a flag, or one of argparse's checked choices
        elif action.type in (int, float):
            _check_number(name, action.dest, value)
        elif action.type is None and action.dest in TEXT:
            _check_text(name, action.dest, str(value), rules)
        else:
            raise CommandNotAllowedError(f"{name}: an option jobs do not vet yet; run it "
                                         "from a shell")


def _option_name(action: argparse.Action) -> str:
    if action.option_strings:
        return max(action.option_strings, key=len)
    return str(action.metavar or action.dest.upper())


def _check_number(name: str, dest: str, value: float) -> None:
    bounds = NUMBERS.get(dest)
    if bounds is None:
        raise CommandNotAllowedError(f"{name}: a number jobs do not bound yet; run it "
                                     "from a shell")
    low, high = bounds
    top = float(os.cpu_count() or 1) if high == CORES else float(high)
    if not low <= value <= top:
        why = " (this machine's cores)" if high == CORES else ""
        raise CommandNotAllowedError(f"{name}: {value} is out of range; allowed "
                                     f"{low:g}..{top:g}{why}")


def _check_text(name: str, dest: str, value: str, rules: PathRules) -> None:
    if re.fullmatch(TEXT[dest], value):
        return
    if dest == "model":  # not a built-in model name: a model YAML the job reads
        rules.read(name, Path(value))
        return
    raise CommandNotAllowedError(f"{name}: {value!r} is not allowed; expected "
                                 f"/{TEXT[dest]}/")
