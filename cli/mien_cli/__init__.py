"""The ``mien`` command, the top layer: it imports each package's ``commands`` module
directly (mien_face: face, fit, render; mien_server: serve; mien_client: bot, record,
replay, render-recording, watch; mien_loadtest: loadtest; this package: demo) and lets
each register its own subcommands, so a package's commands live beside its code and
nothing below this package knows the command exists.

``mien serve`` and ``mien migrate`` parse with the server's commands alone, so a server
process does not import the client, the renderer and the load tool it never uses (about a
second of start-up per node; tests and clusters start many)."""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Sequence
from types import ModuleType

import mien_server.commands

__all__ = ["main", "parser"]

SERVER_COMMANDS = frozenset({"serve", "migrate"})  # what mien_server.commands registers


def _packages() -> tuple[ModuleType, ...]:
    """Every package's commands module, in help order."""
    import mien_client.commands
    import mien_face.commands
    import mien_loadtest.commands
    from mien_cli import livedemo

    return (
        mien_face.commands,
        mien_server.commands,
        mien_client.commands,
        mien_loadtest.commands,
        livedemo,
    )


def parser(packages: tuple[ModuleType, ...] | None = None) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mien", description="mien: expressive-texture avatars")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for commands in _packages() if packages is None else packages:
        commands.register(sub)
    return p


def _join_negative_values(argv: Sequence[str]) -> list[str]:
    """Let ``--gaze -1,0`` mean ``--gaze=-1,0``: argparse takes a value that starts with
    '-' and is not a plain number for an option."""
    out: list[str] = []
    for token in argv:
        if out and out[-1].startswith("--") and "=" not in out[-1] and re.match(r"^-[\d.]", token):
            out[-1] = f"{out[-1]}={token}"
        else:
            out.append(token)
    return out


def _bad_setting(command: str, e: Exception) -> int:
    """A settings ValidationError: one line naming each bad variable, exit 2."""
    from mien_server.settings import describe_error

    print(f"mien {command}: bad setting: {describe_error(e)}", file=sys.stderr)
    return 2


def main(argv: Sequence[str] | None = None) -> int:
    from pydantic import ValidationError

    words = _join_negative_values(sys.argv[1:] if argv is None else argv)
    if words and words[0] in SERVER_COMMANDS:  # a server: none of the client side
        args = parser((mien_server.commands,)).parse_args(words)
        try:
            return int(args.func(args))
        except ValidationError as e:  # a MIEN_* setting (or an option) out of range
            return _bad_setting(args.command, e)
        except KeyboardInterrupt:
            return 130
    args = parser().parse_args(words)
    from mien_client.errors import ClientError
    from mien_face.errors import FaceError

    try:
        return int(args.func(args))
    except (FaceError, ClientError) as e:  # a problem the user can fix: one line, exit 2
        print(f"mien {args.command}: {e}", file=sys.stderr)
        return 2
    except ValidationError as e:  # mien demo / live-demo: a MIEN_* setting out of range
        return _bad_setting(args.command, e)
    except KeyboardInterrupt:
        return 130
