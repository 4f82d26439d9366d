"""The ``sosrl`` command line: one sub-command per module of this package."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

from sosrl import __version__
from sosrl.allocator import keep_freed_memory
from sosrl.cli import bench, compare, doctor, evaluate, play, render, report, study, train
from sosrl.errors import InputError, WriteError

COMMANDS = {
    "train": train,
    "eval": evaluate,
    "study": study,
    "report": report,
    "compare": compare,
    "render": render,
    "play": play,
    "bench": bench,
    "doctor": doctor,
}


def parser() -> argparse.ArgumentParser:
    """The ``sosrl`` argument parser, one sub-parser per command."""
    return _parsers()[0]


def _parsers() -> tuple[argparse.ArgumentParser, dict[str, argparse.ArgumentParser]]:
    top = argparse.ArgumentParser(
        prog="sosrl",
        description="Train and evaluate self-organizing multi-agent systems (IQL on TorchRL).",
    )
    top.add_argument("--version", action="version", version=f"sosrl {__version__}")
    sub = top.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module in COMMANDS.items():
        module.add_parser(sub, name)
    return top, dict(sub.choices)


def parse(argv: list[str]) -> argparse.Namespace:
    """The command line, with a sub-command's options and its positional arguments (a config,
    ``key=value`` overrides) in any order: ``sosrl train --no-progress train.runs=4 --threads
    2`` and ``sosrl train train.runs=4 --threads 2 --no-progress`` are the same."""
    top, commands = _parsers()
    if not argv or argv[0] not in commands:
        return top.parse_args(argv)  # --help, --version, or an unknown command's message
    args = commands[argv[0]].parse_intermixed_args(argv[1:])
    args.command = argv[0]
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``sosrl`` console script; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parse(argv)
    args.argv = argv  # as typed, for the records that name their command (bench JSON)
    logging.getLogger("torchrl").setLevel(logging.WARNING)  # no storage-size chatter
    keep_freed_memory()  # a step's freed tensors serve the next (sosrl.allocator)
    try:
        return COMMANDS[args.command].run(args) or 0
    except InputError as err:  # the user's to fix: one line; anything else is a bug
        print(f"sosrl {args.command}: error: {_one_line(err)}", file=sys.stderr)
        return 2
    except WriteError as err:  # the machine's: a full disk, a permission
        print(f"sosrl {args.command}: error: {_one_line(err)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:  # Ctrl-C: what was written is whole (sosrl.files)
        print(f"sosrl {args.command}: interrupted", file=sys.stderr)
        return 130


def _one_line(err: Exception) -> str:
    """An error's message on one line (a message quoting a file's text may span several)."""
    return " ".join(str(err).split())


if __name__ == "__main__":
    sys.exit(main())
