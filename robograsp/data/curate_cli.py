"""`robograsp dataset rm | mv | merge | split | relabel` (robograsp/data/curate.py)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from robograsp.errors import EpisodeError


def _selection(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    from robograsp.data.curate import Selection, parse_date

    return Selection(
        files=tuple(args.file or ()), outcome=args.outcome, target=args.target,
        task=args.task, since=parse_date(args.since) if args.since else None,
        until=parse_date(args.until, end=True) if args.until else None,
        everything=args.all)


def _report(args: argparse.Namespace, result, verb: str) -> int:  # type: ignore[no-untyped-def]
    if args.json:
        print(json.dumps(result.to_json()))
        return 0
    for src, dst in result.moved:
        print(f"{verb} {src} -> {dst}")
    for src in result.skipped:
        print(f"finished {src} (an earlier run was interrupted)")
    print(f"{len(result.moved) + len(result.skipped)} episodes {verb}"
          + (f" to {result.out}" if result.out is not None else ""))
    return 0


def _guarded(run):  # type: ignore[no-untyped-def]
    """A bad episode file is named with exit 1, like `dataset check`."""
    def handler(args: argparse.Namespace) -> int:
        try:
            return int(run(args))
        except EpisodeError as exc:
            print(f"robograsp: error: {exc}", file=sys.stderr)
            return 1
    return handler


def _dry(args: argparse.Namespace, root: Path) -> int:
    from robograsp.data.curate import select

    picked = select(root, _selection(args))
    for p in picked:
        print(f"would move {p}")
    print(f"{len(picked)} episodes selected (dry run: nothing moved)")
    return 0


@_guarded
def _cmd_rm(args: argparse.Namespace) -> int:
    from robograsp.data.curate import remove

    if args.dry_run:
        return _dry(args, args.dir)
    return _report(args, remove(args.dir, _selection(args)), "trashed")


@_guarded
def _cmd_mv(args: argparse.Namespace) -> int:
    from robograsp.data.curate import move

    if args.dry_run:
        return _dry(args, args.src)
    return _report(args, move(args.src, args.dst, _selection(args)), "moved")


@_guarded
def _cmd_merge(args: argparse.Namespace) -> int:
    from robograsp.data.curate import merge

    return _report(args, merge(args.sources, args.out), "merged")


@_guarded
def _cmd_split(args: argparse.Namespace) -> int:
    from robograsp.data.curate import split

    return _report(args, split(args.dir, args.out, by=args.by, fraction=args.fraction,
                               seed=args.seed), "linked")


@_guarded
def _cmd_relabel(args: argparse.Namespace) -> int:
    from robograsp.data.curate import relabel

    changed = [str(p) for p in args.files if relabel(p, args.outcome)]
    if args.json:
        print(json.dumps({"relabelled": changed}))
    else:
        print(f"{len(changed)} of {len(args.files)} episodes relabelled {args.outcome}")
    return 0


def _add_selectors(p: argparse.ArgumentParser) -> None:
    p.add_argument("--file", action="append", default=None, metavar="NAME",
                   help="an episode by file name or path (repeatable)")
    p.add_argument("--outcome", choices=["success", "failure"], default=None)
    p.add_argument("--target", default=None)
    p.add_argument("--task", default=None)
    p.add_argument("--since", default=None, help="created on or after (YYYY-MM-DD, UTC)")
    p.add_argument("--until", default=None, help="created on or before (YYYY-MM-DD, UTC)")
    p.add_argument("--all", action="store_true", help="every episode (no other selector)")
    p.add_argument("--dry-run", action="store_true", help="list the selection, move nothing")
    p.add_argument("--json", action="store_true")


def add_curation_commands(dsub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    rm = dsub.add_parser("rm", help="move selected episodes to DIR/trash/ (nothing deleted)")
    rm.add_argument("dir", type=Path)
    _add_selectors(rm)
    rm.set_defaults(handler=_cmd_rm)
    mv = dsub.add_parser("mv", help="move selected episodes to another folder (never "
                                    "overwrites; restore: mv DIR/trash DIR --file NAME)")
    mv.add_argument("src", type=Path)
    mv.add_argument("dst", type=Path)
    _add_selectors(mv)
    mv.set_defaults(handler=_cmd_mv)
    me = dsub.add_parser("merge", help="a new folder with the episodes of several (name "
                                       "clashes refused; sources untouched)")
    me.add_argument("sources", type=Path, nargs="+")
    me.add_argument("--out", type=Path, required=True, help="a new folder")
    me.add_argument("--json", action="store_true")
    me.set_defaults(handler=_cmd_merge)
    sp = dsub.add_parser("split", help="a new folder with one sub-folder per group (by "
                                       "outcome, target, task, date) or train/ + val/")
    sp.add_argument("dir", type=Path)
    sp.add_argument("--out", type=Path, required=True, help="a new folder")
    sp.add_argument("--by", choices=["outcome", "target", "task", "date"], default=None)
    sp.add_argument("--fraction", type=float, default=None,
                    help="this fraction of episodes in val/, the rest in train/")
    sp.add_argument("--seed", type=int, default=0)
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(handler=_cmd_split)
    rl = dsub.add_parser("relabel", help="set the outcome of episodes (atomic rewrite)")
    rl.add_argument("files", type=Path, nargs="+")
    rl.add_argument("--outcome", required=True, choices=["success", "failure"])
    rl.add_argument("--json", action="store_true")
    rl.set_defaults(handler=_cmd_relabel)
