"""`terra-ros` command line: one sub-command per module in :mod:`terra_ros.commands`.

Every sub-command module exposes ``add_parser(subparsers)`` and ``run(args) -> int``.
Expected failures (bad config, bad bag, impossible parameters) print one line
``terra-ros: error: ...`` and exit non-zero, never a traceback.
"""
from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS = ("sim", "record", "replay", "estimate", "analyze", "published", "baginfo", "demo", "steady",
            "launch")


class CommandError(Exception):
    """An expected, user-facing failure: printed as one line, exit code 2."""


def check_output_file(path, option: str, force: bool = False) -> None:
    """Refuse an output file that would replace existing data (unless ``force``) or that
    cannot be created; checked before any work is done."""
    from pathlib import Path

    p = Path(path).expanduser()
    if p.is_dir():
        raise CommandError(f"{option} {path}: is a directory, expected a file name")
    if p.exists() and not force:
        raise CommandError(f"{option} {path} exists already (not overwriting; use --force)")
    parent = p.resolve().parent
    if not parent.is_dir():
        why = "is not a directory" if parent.exists() else "does not exist"
        raise CommandError(f"{option} {path}: directory {parent} {why}")


def one_line_errors(parser: argparse.ArgumentParser, name: str) -> argparse.ArgumentParser:
    """Make ``parser`` report argument errors as one line ``terra-ros NAME: error: ...``,
    exit code 2 (the CLI's convention), instead of argparse's usage block."""
    def error(message: str):
        print(f"terra-ros {name}: error: {message}", file=sys.stderr)
        sys.exit(2)

    parser.error = error
    return parser


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser; with ``argv`` naming a sub-command only that module is imported (fast start)."""
    parser = argparse.ArgumentParser(prog="terra-ros", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    names = COMMANDS
    if argv:
        wanted = [m for m in COMMANDS if m == argv[0].replace("-", "")]
        names = wanted or COMMANDS
    for name in names:
        try:
            mod = importlib.import_module(f"terra_ros.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"terra_ros.commands.{name}":
                continue
            raise
        p = mod.add_parser(sub)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    from .core.config import ConfigError
    from .core.model import ModelError
    from .core.testbed import SimulationError

    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(argv).parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except BrokenPipeError:             # `terra-ros ... | head`: the reader left, say nothing
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except (CommandError, ConfigError, ModelError, SimulationError, OSError) as exc:
        print(f"terra-ros: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("terra-ros: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    # `python -m terra_ros.cli`: run the imported module's main, so that the commands'
    # `from ..cli import CommandError` is the class caught there (not a __main__ copy)
    from terra_ros.cli import main as _main
    sys.exit(_main())
