"""The `vistracker` command: one subcommand per job a user runs."""
from __future__ import annotations

import argparse
import logging
import sys

from vistracker_ros.cli import (bench_cmd, data_cmd, demo_cmd, eval_cmd, node_cmd, prefit_cmd, prepare_cmd, run_cmd,
                                train_cmd)

__all__ = ["main"]

# Each module offers add_parser(subparsers) and run(args) -> exit code.
COMMANDS = {
    "eval": eval_cmd,
    "demo": demo_cmd,
    "prepare": prepare_cmd,
    "data": data_cmd,
    "train": train_cmd,
    "prefit": prefit_cmd,
    "bench": bench_cmd,
    "run": run_cmd,
    "node": node_cmd,
}

# Errors a user can cause with their input (VistrackerError, a missing file); anything else is a
# bug and keeps its traceback.
def _user_errors() -> tuple[type[Exception], ...]:
    from vistracker_ros.errors import VistrackerError

    return (VistrackerError, FileNotFoundError)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The whole parser, or with ``command`` that subcommand's alone: some build their options
    from the modules they run (torch and roma among them, seconds to import), and each node's
    process is a `vistracker node` command."""
    parser = argparse.ArgumentParser(
        prog="vistracker",
        description="Visibility-aware human-object tracking from one RGB camera (VisTracker, CVPR 2023).",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, module in COMMANDS.items():
        if command in (None, name):
            module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    command = next((a for a in argv if not a.startswith("-")), None)
    args = build_parser(command if command in COMMANDS else None).parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return COMMANDS[args.command].run(args)
    except _user_errors() as exc:
        print(f"vistracker {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
