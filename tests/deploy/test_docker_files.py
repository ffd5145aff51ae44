"""docker/compose.yaml and docker/Dockerfile, checked without a Docker daemon: the compose
file is valid under the Compose Specification's JSON schema (vendored in compose-spec/),
every MIEN_* variable it or the image sets is a real setting with a value the server
accepts, the cluster profile's haproxy variables are the ones docker/haproxy.cfg reads
(and haproxy accepts the file with them), the start order runs the migration once before
any node, and `mien migrate` (compose's migrate service) migrates a real PostgreSQL
database. tests/test_wheel.py runs the image's install steps and entrypoint."""

from __future__ import annotations

import asyncio
import ipaddress
import json
import os
import re
import subprocess
import sys
import uuid
from pathlib import Path
from typing import Any

import jsonschema_rs
import pytest
import yaml
from deploy_helpers import haproxy_binary
from dockerfile import read
from serve_process import without_mien

from mien_server.settings import Settings

ROOT = Path(__file__).resolve().parents[2]
COMPOSE = ROOT / "docker" / "compose.yaml"
SCHEMA = Path(__file__).with_name("compose-spec") / "compose-spec.json"
HAPROXY_CFG = ROOT / "docker" / "haproxy.cfg"
IMAGE = "mien:latest"
# read by app.py from the environment, not a Settings field
EXTRA_MIEN_VARS = {"MIEN_NODE_MODULES"}
PG = ("127.0.0.1", 5432, "postgres")

VAR = re.compile(r"\$\{(\w+)(?::?([-?])([^}]*))?\}")


def interpolate(value: Any, env: dict[str, str]) -> Any:
    """Compose's ${VAR}, ${VAR:-default} and ${VAR:?message} over every string."""
    if isinstance(value, dict):
        return {k: interpolate(v, env) for k, v in value.items()}
    if isinstance(value, list):
        return [interpolate(v, env) for v in value]
    if not isinstance(value, str):
        return value

    def one(m: re.Match[str]) -> str:
        name, op, arg = m.group(1), m.group(2), m.group(3) or ""
        got = env.get(name, "")
        if op == "?" and not got:
            raise AssertionError(f"compose needs {name}: {arg}")
        return got or (arg if op == "-" else "")

    return VAR.sub(one, value.replace("$$", "\0")).replace("\0", "$")


def compose(env: dict[str, str] | None = None) -> dict[str, Any]:
    doc = interpolate(yaml.safe_load(COMPOSE.read_text()), env or {})
    assert isinstance(doc, dict)
    return doc


def mien_services(doc: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {n: s for n, s in doc["services"].items() if s.get("image") == IMAGE}


def test_compose_is_valid_under_the_compose_spec_schema() -> None:
    validator = jsonschema_rs.validator_for(json.loads(SCHEMA.read_text()))
    doc = compose()
    errors = [f"{e.instance_path}: {e.message}" for e in validator.iter_errors(doc)]
    assert errors == []
    # the check can fail: a misspelt key is refused
    bad = compose()
    bad["services"]["mien"]["helthcheck"] = bad["services"]["mien"].pop("depends_on")
    assert not validator.is_valid(bad)


def test_every_mien_variable_is_a_real_setting_with_a_value_it_accepts(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    fields = {f"MIEN_{name.upper()}" for name in Settings.model_fields}
    doc = compose({"MIEN_SECRET": "s" * 40})
    image_env = read(ROOT / "docker" / "Dockerfile")[-1].env()
    sources = {"the Dockerfile's ENV": image_env}
    for name, service in mien_services(doc).items():
        sources[f"compose service {name}"] = service.get("environment", {})
    assert len(sources) >= 5  # migrate, mien, mien2, mien3 and the image
    for where, env in sources.items():
        assert isinstance(env, dict), f"{where}: environment as a mapping"
        unknown = {k for k in env if k.startswith("MIEN_")} - fields - EXTRA_MIEN_VARS
        assert not unknown, f"{where} sets {sorted(unknown)}, which no setting reads"
        for k in list(os.environ):
            if k.startswith("MIEN_"):
                monkeypatch.delenv(k)
        for k, v in {**image_env, **env}.items():
            if k.startswith("MIEN_") and k not in EXTRA_MIEN_VARS:
                monkeypatch.setenv(k, str(v))
        settings = Settings()  # a bad value is a ValidationError naming it
        assert settings.port == int(image_env["MIEN_PORT"])
    node = Settings()  # compose service mien3's, the last
    assert node.database_url and node.database_url.startswith("postgresql+asyncpg://")
    assert node.database_url.endswith("@postgres:5432/mien")


def test_the_cluster_profile_wires_haproxy_to_the_nodes() -> None:
    doc = compose()
    services = doc["services"]
    lb = services["haproxy"]
    assert lb["profiles"] == ["cluster"]
    cfg = HAPROXY_CFG.read_text()
    read_by_cfg = set(re.findall(r"\$\{(\w+)", cfg))
    set_by_compose = set(lb["environment"])
    assert set_by_compose == read_by_cfg, (set_by_compose, read_by_cfg)
    assert any(v.endswith(":/usr/local/etc/haproxy/haproxy.cfg:ro") for v in lb["volumes"])
    port = read(ROOT / "docker" / "Dockerfile")[-1].env()["MIEN_PORT"]
    nodes = [lb["environment"][f"MIEN_NODE{i}"] for i in (1, 2, 3)]
    names = [n.split(":")[0] for n in nodes]
    assert all(n.endswith(f":{port}") for n in nodes), nodes
    assert set(names) <= set(mien_services(doc)) and len(set(names)) == 3
    assert set(lb["depends_on"]) == set(names)
    assert all(c["condition"] == "service_healthy" for c in lb["depends_on"].values())
    # the nodes believe X-Forwarded-For from haproxy's fixed address, and only that
    (net,) = lb["networks"]
    lb_ip = ipaddress.ip_address(lb["networks"][net]["ipv4_address"])
    subnet = ipaddress.ip_network(doc["networks"][net]["ipam"]["config"][0]["subnet"])
    assert lb_ip in subnet
    for name in names:
        assert services[name]["environment"]["MIEN_TRUSTED_PROXIES"] == str(lb_ip)
    # haproxy accepts the file with compose's values (the names resolve only in compose:
    # init-addr none leaves those servers down instead of failing)
    r = subprocess.run(
        [haproxy_binary(), "-c", "-f", str(HAPROXY_CFG)],
        env={"PATH": os.environ.get("PATH", ""), **lb["environment"]},
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert r.returncode == 0, r.stdout + r.stderr


def test_start_order_health_checks_and_one_url() -> None:
    doc = compose()
    services = doc["services"]
    final = read(ROOT / "docker" / "Dockerfile")[-1]
    assert final.all("HEALTHCHECK"), "the nodes' health comes from the image"
    for infra in ("postgres", "redis"):
        assert services[infra]["healthcheck"]["test"], infra
    assert services["migrate"]["command"] == ["migrate"]
    assert services["migrate"]["depends_on"]["postgres"]["condition"] == "service_healthy"
    assert services["migrate"]["restart"] == "no"
    nodes = {n: s for n, s in mien_services(doc).items() if n != "migrate"}
    assert set(nodes) == {"mien", "mien2", "mien3"}
    for name, s in nodes.items():
        assert s["command"] == ["serve"]
        deps = {k: v["condition"] for k, v in s["depends_on"].items()}
        assert deps == {
            "postgres": "service_healthy",
            "redis": "service_healthy",
            "migrate": "service_completed_successfully",
        }, name
        drain_s = float(s["environment"]["MIEN_DRAIN_S"])
        grace = float(s["stop_grace_period"].removesuffix("s"))
        assert grace > drain_s, f"{name}: SIGKILL after {grace} s cuts a {drain_s} s drain"
        assert any(v.endswith(":/data") for v in s["volumes"]), "the shared secret"
    # without a profile, one node and one URL: its published port is its public URL's
    plain = [n for n, s in services.items() if "profiles" not in s]
    assert set(plain) == {"postgres", "redis", "migrate", "mien"}
    (published,) = services["mien"]["ports"]
    assert services["mien"]["environment"]["MIEN_PUBLIC_URL"] == (
        f"http://localhost:{published.split(':')[0]}"
    )
    redis_args = services["redis"]["command"]
    assert redis_args[redis_args.index("--save") + 1] == ""
    assert redis_args[redis_args.index("--appendonly") + 1] == "no"


def postgres_or_skip() -> Any:
    asyncpg = pytest.importorskip("asyncpg")

    async def probe() -> None:
        con = await asyncpg.connect(host=PG[0], port=PG[1], user=PG[2], database="postgres")
        await con.close()

    try:
        asyncio.run(probe())
    except (OSError, asyncpg.PostgresError) as e:
        msg = f"no PostgreSQL at {PG[0]}:{PG[1]}: {e}"
        if os.environ.get("CI") == "true":
            pytest.fail(msg)
        pytest.skip(msg)
    return asyncpg


@pytest.mark.slow
def test_mien_migrate_brings_a_fresh_postgresql_database_to_head_once(tmp_path: Path) -> None:
    """What compose's migrate service runs, on a real PostgreSQL (a database of its own)."""
    from alembic.script import ScriptDirectory

    from mien_server.store.migrate import alembic_config

    asyncpg = postgres_or_skip()
    db = f"mien_deploy_{uuid.uuid4().hex[:10]}"

    async def admin(sql: str) -> None:
        con = await asyncpg.connect(host=PG[0], port=PG[1], user=PG[2], database="postgres")
        try:
            await con.execute(sql)
        finally:
            await con.close()

    async def version() -> str:
        con = await asyncpg.connect(host=PG[0], port=PG[1], user=PG[2], database=db)
        try:
            return str(await con.fetchval("SELECT version_num FROM alembic_version"))
        finally:
            await con.close()

    def migrate(url: str, timeout: float) -> subprocess.CompletedProcess[str]:
        """``mien migrate`` with MIEN_DATABASE_URL=url and no other MIEN_* variable."""
        return subprocess.run(
            [sys.executable, "-m", "mien_cli", "migrate"],
            env={**without_mien(), "MIEN_DATABASE_URL": url},
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=timeout,
        )

    asyncio.run(admin(f'CREATE DATABASE "{db}"'))
    try:
        head = ScriptDirectory.from_config(alembic_config()).get_current_head()
        for _ in range(2):  # a second run (a restarted migrate service) changes nothing
            r = migrate(f"postgresql+asyncpg://{PG[2]}@{PG[0]}:{PG[1]}/{db}", 120)
            assert r.returncode == 0, r.stderr
            assert f"/{db} is at revision {head}" in r.stdout
            assert asyncio.run(version()) == head
        # and a database it cannot reach is one clear line and exit 1
        r = migrate(f"postgresql+asyncpg://{PG[2]}:pw@{PG[0]}:1/{db}", 60)
        assert r.returncode == 1
        assert "mien migrate: cannot migrate" in r.stderr and ":***@" in r.stderr
        assert "pw@" not in r.stderr
    finally:
        asyncio.run(admin(f'DROP DATABASE IF EXISTS "{db}" WITH (FORCE)'))
