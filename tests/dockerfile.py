"""A reader for docker/Dockerfile's final stage, enough for the tests that run its steps
without a Docker daemon: instructions with their line continuations joined, ENV as a
dict, and the exec-form (JSON) ENTRYPOINT, CMD and HEALTHCHECK commands."""

from __future__ import annotations

import json
import shlex
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class Stage:
    base: str
    name: str | None
    steps: list[tuple[str, str]] = field(default_factory=list)  # (INSTRUCTION, arguments)

    def all(self, instruction: str) -> list[str]:
        return [args for ins, args in self.steps if ins == instruction]

    def last(self, instruction: str) -> str:
        found = self.all(instruction)
        assert found, f"the stage has no {instruction}"
        return found[-1]

    def env(self) -> dict[str, str]:
        out: dict[str, str] = {}
        for args in self.all("ENV"):
            words = shlex.split(args)
            for w in words:
                assert "=" in w, f"ENV {args!r}: use the KEY=value form"
                k, v = w.split("=", 1)
                out[k] = v
        return out

    def exec_form(self, instruction: str) -> list[str]:
        args = self.last(instruction)
        if instruction == "HEALTHCHECK":
            args = args[args.index("CMD") + 3 :]
        value = json.loads(args)
        assert isinstance(value, list) and all(isinstance(v, str) for v in value), args
        return value

    def healthcheck_options(self) -> dict[str, str]:
        args = self.last("HEALTHCHECK")
        head = args[: args.index("CMD")]
        return dict(w.removeprefix("--").split("=", 1) for w in head.split())


def read(path: Path) -> list[Stage]:
    """The stages of a Dockerfile, in order."""
    lines: list[str] = []
    pending = ""
    for raw in path.read_text().splitlines():
        if raw.lstrip().startswith("#") and not pending:
            continue
        if raw.lstrip().startswith("#"):
            continue  # a comment inside a continued instruction
        if raw.endswith("\\"):
            pending += raw[:-1] + " "
            continue
        line = (pending + raw).strip()
        pending = ""
        if line:
            lines.append(line)
    stages: list[Stage] = []
    for line in lines:
        ins, _, args = line.partition(" ")
        ins = ins.upper()
        if ins == "FROM":
            words = args.split()
            name = words[2] if len(words) >= 3 and words[1].upper() == "AS" else None
            stages.append(Stage(words[0], name))
        else:
            assert stages, f"{ins} before FROM"
            stages[-1].steps.append((ins, " ".join(args.split())))
    return stages
