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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="terra-ros", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMANDS:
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

    args = build_parser().parse_args(argv)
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
