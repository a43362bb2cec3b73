"""`terra-ros` command line: one sub-command per module in :mod:`terra_ros.commands`.

Every sub-command module exposes ``add_parser(subparsers)`` and ``run(args) -> int``.
Expected failures (bad config, bad bag, impossible parameters) print one line
``terra-ros: error: ...`` and exit non-zero, never a traceback.
"""
from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS = ("sim", "record", "replay", "estimate", "analyze", "published", "baginfo", "demo")


class CommandError(Exception):
    """An expected, user-facing failure: printed as one line, exit code 2."""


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
    except (CommandError, ConfigError, ModelError, SimulationError, FileNotFoundError) as exc:
        print(f"terra-ros: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("terra-ros: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
