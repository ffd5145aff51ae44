"""The ``mien`` command. Each package registers its own subcommands (mien_face: face,
fit, render; mien_server: serve; mien_client: bot, record, replay, watch, ...); this
module only gathers them, so a package's commands live beside its code."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from mien_face.errors import FaceError

# Modules with a ``register(subparsers)`` function, in help order.
PLUGINS = ("mien_face.commands", "mien_server.commands", "mien_client.commands")


class CommandError(Exception):
    """A problem the user can fix: printed without a traceback, exit status 2."""


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mien", description="mien: expressive-texture avatars")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in PLUGINS:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name == name:  # that package has no commands (yet)
                continue
            raise
        module.register(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (FaceError, CommandError) as e:
        print(f"mien {args.command}: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
