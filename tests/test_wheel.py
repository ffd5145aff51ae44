"""A wheel built from the repository is the whole of mien: installed into a fresh venv
(its dependencies borrowed from the development venv through a .pth, so nothing is
downloaded), ``mien serve`` from that venv serves the web client at / and its JS modules
with the right content types, and the face data the page fetches, all from the installed
packages, none from the checkout."""

from __future__ import annotations

import os
import re
import shutil
import socket
import subprocess
import sys
import sysconfig
import time
import zipfile
from pathlib import Path

import httpx
import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.slow


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def repo_files() -> list[str]:
    """Tracked and new (not ignored) files: what a commit of this tree would hold."""
    out = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.splitlines()
    return [f for f in out if (ROOT / f).is_file()]


def web_files() -> list[str]:
    """client_web/'s files the browser loads (its own tests and README stay behind)."""
    return sorted(
        f.removeprefix("client_web/")
        for f in repo_files()
        if f.startswith("client_web/")
        and not f.startswith("client_web/test/")
        and f.endswith((".html", ".js", ".css"))
    )


@pytest.fixture(scope="module")
def source(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of the tree: the build leaves no build/ or egg-info in the checkout, and what
    the server sends is compared with what the wheel was built from."""
    src = tmp_path_factory.mktemp("src")
    for f in repo_files():
        (src / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / f, src / f)
    return src


@pytest.fixture(scope="module")
def wheel(source: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    src = source
    out = tmp_path_factory.mktemp("wheel")
    r = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation"]
        + ["--no-index", "-q", "-w", str(out), str(src)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    (whl,) = out.glob("mien-*.whl")
    return whl


def test_the_wheel_holds_the_web_client_and_the_face_data(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    missing = [f"mien_web/{f}" for f in web_files() if f"mien_web/{f}" not in names]
    assert missing == []
    for data in ("face/mesh.json", "face/expressions.json", "fields.json"):
        assert f"mien_protocol/shared/{data}" in names
    # every module of every package, under its package name
    roots = {"protocol/", "face/", "server/", "client_py/", "loadtest/", "cli/"}
    modules = [
        f.split("/", 1)[1]
        for f in repo_files()
        if f.endswith(".py") and any(f.startswith(r + "mien_") for r in roots)
    ]
    assert modules and [m for m in modules if m not in names] == []


@pytest.fixture(scope="module")
def venv(wheel: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    home = tmp_path_factory.mktemp("venv")
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(home)], check=True)
    python = home / "bin" / "python"
    r = subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(python), "install", "-q"]
        + ["--no-deps", "--no-index", str(wheel)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    # The dependencies (fastapi, numpy, ...) from the development venv. A path added by a
    # .pth is not itself a site folder, so its editable-install hook is not run: mien
    # comes from the wheel alone.
    site = Path(
        subprocess.run(
            [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    )
    (site / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return home


def clean_env() -> dict[str, str]:
    return {
        k: v
        for k, v in os.environ.items()
        if not k.startswith("MIEN_") and k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")
    }


def test_the_installed_packages_are_the_wheels(venv: Path, tmp_path: Path) -> None:
    r = subprocess.run(
        [str(venv / "bin" / "python"), "-c"]
        + [
            "import mien_cli, mien_protocol.data as d, mien_server.app as a; "
            "print(mien_cli.__file__); print(d.face_dir()); print(a.CLIENT_DIR)"
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=clean_env(),
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    for line in r.stdout.splitlines():
        assert Path(line).resolve().is_relative_to(venv.resolve()), line


def test_mien_serve_from_the_wheel_serves_the_page_and_its_modules(
    venv: Path, source: Path, tmp_path: Path
) -> None:
    port = free_port()
    log = tmp_path / "serve.log"
    with log.open("w") as out:
        proc = subprocess.Popen(
            [str(venv / "bin" / "mien"), "serve", "--host", "127.0.0.1", "--port", str(port)]
            + ["--data", str(tmp_path / "data")],
            cwd=tmp_path,
            env=clean_env(),
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            assert proc.poll() is None, log.read_text()
            try:
                page = httpx.get(base + "/", timeout=5)
                break
            except httpx.TransportError:
                assert time.monotonic() < deadline, log.read_text()
                time.sleep(0.2)
        assert page.status_code == 200
        assert page.headers["content-type"].startswith("text/html")
        assert page.text == (source / "client_web" / "index.html").read_text()
        (entry,) = re.findall(r'<script type="module" src="([^"]+)"', page.text)
        # the page's entry module and every module beside it, byte for byte
        for rel in [entry, *(f for f in web_files() if f.endswith(".js"))]:
            js = httpx.get(f"{base}/{rel}", timeout=5)
            assert js.status_code == 200, rel
            assert js.headers["content-type"].startswith(
                ("text/javascript", "application/javascript")
            ), (rel, js.headers["content-type"])
            assert js.content == (source / "client_web" / rel).read_bytes(), rel
        mesh = httpx.get(base + "/protocol/face/mesh.json", timeout=5)
        assert mesh.status_code == 200
        assert mesh.content == (source / "protocol" / "face" / "mesh.json").read_bytes()
    finally:
        proc.terminate()
        proc.wait(timeout=20)


def test_the_images_install_steps_and_entrypoint_run_the_same_in_a_fresh_venv(
    venv: Path, tmp_path: Path
) -> None:
    """docker/Dockerfile without a Docker daemon: its final stage is a slim Python 3.11
    that installs the wheel (with the extras named there) and runs as a non-root user; its
    ENV, WORKDIR, ENTRYPOINT + CMD (``mien serve``), HEALTHCHECK command and STOPSIGNAL run
    here against this wheel's venv, with the image's paths mapped into a temporary folder
    (/opt/mien/node_modules: the checkout's ``npm ci`` tree, made from the lock file the
    vendor stage installs) and the host 127.0.0.1 instead of 0.0.0.0."""
    import importlib.metadata
    import signal

    from dockerfile import read

    *_, final = read(ROOT / "docker" / "Dockerfile")
    assert re.fullmatch(r"python:3\.11-slim(-\w+)?", final.base), final.base
    user = final.last("USER")
    assert user not in ("root", "0"), user
    kinds = [ins for ins, _ in final.steps]
    assert max(i for i, k in enumerate(kinds) if k == "RUN") < kinds.index("USER")
    (install,) = [r for r in final.all("RUN") if "pip install" in r]
    m = re.search(r"mien-\*\.whl\)\[([\w,]+)\]", install)
    assert m, install
    extras = set(m.group(1).split(","))
    # every requirement of those extras is importable in the venv (the image's pip
    # install resolves the same set from PyPI)
    needed = [
        r.split(";")[0].split(">")[0].split("=")[0].split("[")[0].strip()
        for r in importlib.metadata.requires("mien") or []
        if any(f'extra == "{e}"' in r for e in extras)
    ]
    assert needed, extras
    for name in needed:
        importlib.metadata.version(name)

    paths = {"/data": str(tmp_path / "data"), "/opt/mien": str(ROOT)}

    def mapped(value: str) -> str:
        for image_path, here in paths.items():
            if value == image_path or value.startswith(image_path + "/"):
                return here + value[len(image_path) :]
        return value

    image_env = {k: mapped(v) for k, v in final.env().items()}
    assert image_env["MIEN_HOST"] == "0.0.0.0" and image_env["MIEN_PORT"] == "8000"
    vendored = Path(image_env["MIEN_NODE_MODULES"]) / "@vladmandic" / "human" / "dist"
    if not vendored.is_dir():
        pytest.fail(f"{vendored} is missing: run `npm ci` (make does it)")
    port = free_port()
    env = {**clean_env(), **image_env, "MIEN_HOST": "127.0.0.1", "MIEN_PORT": str(port)}
    env["PATH"] = f"{venv / 'bin'}:{env.get('PATH', '')}"
    workdir = Path(mapped(final.last("WORKDIR")))
    workdir.mkdir(parents=True)
    command = final.exec_form("ENTRYPOINT") + final.exec_form("CMD")
    assert command == ["mien", "serve"]
    health = final.exec_form("HEALTHCHECK")
    assert "/healthz" in health[-1]
    assert final.last("STOPSIGNAL") == "SIGTERM"

    # compose's migrate service: the same entrypoint with `migrate`
    migrated = subprocess.run(
        [str(venv / "bin" / command[0]), "migrate"],
        cwd=workdir,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert migrated.returncode == 0, migrated.stderr
    assert "is at revision" in migrated.stdout

    log = tmp_path / "serve.log"
    with log.open("w") as out:
        proc = subprocess.Popen(
            [str(venv / "bin" / command[0]), *command[1:]],
            cwd=workdir,
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    try:
        start_period = float(final.healthcheck_options()["start-period"].removesuffix("s"))
        deadline = time.monotonic() + start_period + 60
        while True:  # the HEALTHCHECK command, as Docker runs it
            assert proc.poll() is None, log.read_text()
            check = subprocess.run(health, env=env, capture_output=True, timeout=30)
            if check.returncode == 0:
                break
            assert time.monotonic() < deadline, (check.stderr, log.read_text())
            time.sleep(0.5)
        base = f"http://127.0.0.1:{port}"
        assert httpx.get(base + "/readyz", timeout=5).json()["ready"] is True
        page = httpx.get(base + "/", timeout=5)
        assert page.status_code == 200 and "<script" in page.text
        tracker = httpx.get(base + "/vendor/human/dist/human.esm.js", timeout=5)
        assert tracker.status_code == 200
        assert tracker.content == (vendored / "human.esm.js").read_bytes()
        assert (tmp_path / "data" / "secret").is_file(), "the secret lives in the volume"
        proc.send_signal(getattr(signal, final.last("STOPSIGNAL")))
        assert proc.wait(timeout=15) == 0, log.read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
