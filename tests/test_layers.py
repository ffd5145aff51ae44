"""The packages stand on each other in one direction only (docs/ARCHITECTURE.md, Layers):
every import of a mien package, in every module, is checked against the layer table, and
the ``mien`` command is the top package's, gathering every package's subcommands."""

from __future__ import annotations

import ast
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# package -> (source folder, the mien packages it may import)
LAYERS: dict[str, tuple[str, set[str]]] = {
    "mien_protocol": ("protocol", set()),
    "mien_face": ("face", {"mien_protocol"}),
    "mien_server": ("server", {"mien_protocol", "mien_face"}),
    "mien_client": ("client_py", {"mien_protocol", "mien_face"}),
    "mien_loadtest": ("loadtest", {"mien_protocol", "mien_face", "mien_server", "mien_client"}),
    "mien_cli": (
        "cli",
        {"mien_protocol", "mien_face", "mien_server", "mien_client", "mien_loadtest"},
    ),
}


def mien_imports(path: Path) -> set[str]:
    """Top-level mien packages a module imports (at module level or inside functions)."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        else:
            continue
        found.update(n.split(".")[0] for n in names if n.startswith("mien_"))
    return found


@pytest.mark.parametrize("package", sorted(LAYERS))
def test_a_package_imports_only_the_layers_below_it(package: str) -> None:
    folder, allowed = LAYERS[package]
    modules = sorted((ROOT / folder / package).rglob("*.py"))
    assert modules, f"no modules under {folder}/{package}"
    wrong = {
        str(m.relative_to(ROOT)): sorted(mien_imports(m) - allowed - {package}) for m in modules
    }
    assert {m: w for m, w in wrong.items() if w} == {}


def test_every_mien_package_has_a_layer() -> None:
    packages = {p.name for p in ROOT.glob("*/mien_*") if (p / "__init__.py").exists()}
    assert packages == set(LAYERS)


def test_the_mien_command_is_the_top_package_and_gathers_every_subcommand() -> None:
    (script,) = (e for e in metadata.entry_points(group="console_scripts") if e.name == "mien")
    assert script.value == "mien_cli:main"
    r = subprocess.run(
        [sys.executable, "-m", "mien_cli", "--help"], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0, r.stderr
    # argparse lists each subcommand on its own line, indented four spaces, then its help
    listed = [
        line.split()[0]
        for line in r.stdout.splitlines()
        if line.startswith("    ") and not line.startswith("     ")
    ]
    assert listed == [
        "face",
        "fit",
        "render",
        "serve",
        "migrate",
        "bot",
        "record",
        "replay",
        "render-recording",
        "watch",
        "drive",
        "loadtest",
        "demo",
    ]


def test_a_bad_value_is_one_line_and_exit_2() -> None:
    r = subprocess.run(
        [sys.executable, "-m", "mien_cli", "bot", "--count", "0", "--room", "x", "--random"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert (r.returncode, r.stderr) == (
        2,
        "mien bot: --count must be within 1..128 (a room holds 128 avatars)\n",
    )
