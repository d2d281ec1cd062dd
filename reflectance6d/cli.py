"""The ``reflectance6d`` console command.

Each subcommand lives in its own module under ``reflectance6d/commands/`` and exposes
``register(subparsers)``, which adds its parser and sets ``handler`` (a function taking
the parsed arguments and returning an exit code). Heavy imports happen inside the
handlers so that ``--help`` stays fast. Add a module to ``COMMAND_MODULES`` to add a
subcommand.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from .errors import Reflectance6DError

__all__ = ["main", "build_parser", "COMMAND_MODULES"]

COMMAND_MODULES = [
    "reflectance6d.commands.demo",
    "reflectance6d.commands.capture",
    "rig.devices.cli",
    "reflectance6d.commands.bench",
    "reflectance6d.commands.relight",
    "reflectance6d.commands.info",
    "reflectance6d.commands.export",
    "reflectance6d.commands.verify",
    "reflectance6d.commands.calibrate",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="reflectance6d",
        description="Capture, store and relight multi-view 6D reflectance fields by dual photography.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.handler(args) or 0)
    except Reflectance6DError as exc:
        print(f"reflectance6d {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"reflectance6d {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
