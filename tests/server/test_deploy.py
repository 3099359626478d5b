"""docker-compose.yml and Dockerfile, checked without a container engine: services, commands that the CLI
accepts, environment that the settings accept, files that the image copies."""

from __future__ import annotations

import json
import re
from pathlib import Path

import yaml

from cli import build_parser
from server.settings import Settings

ROOT = Path(__file__).resolve().parents[2]


def compose() -> dict:
    return yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def test_compose_has_the_scale_out_services() -> None:
    services = compose()["services"]
    assert set(services) == {"api", "worker", "viewer", "postgres", "redis"}
    assert "ports" not in services["worker"] and "container_name" not in services["worker"]  # scalable
    assert services["worker"]["deploy"]["replicas"] >= 1
    assert services["api"]["depends_on"]["postgres"]["condition"] == "service_healthy"


def test_compose_commands_and_environment_are_valid() -> None:
    parser = build_parser()
    for name, service in compose()["services"].items():
        command = service.get("command")
        if command and command[0] == "tigrasp":
            parser.parse_args(command[1:])  # exits on an unknown flag
        env = {k: v for k, v in (service.get("environment") or {}).items() if k.startswith("TIGRASP_")}
        if env:
            fields = {k.removeprefix("TIGRASP_").lower(): v for k, v in env.items()}
            assert set(fields) <= set(Settings.model_fields), name
            settings = Settings(**{k: v for k, v in fields.items() if not str(v).startswith("${")})
            assert settings.queue == "celery" and settings.database_url.startswith("postgresql+psycopg://")


def test_dockerfile_copies_what_exists_and_runs_the_api() -> None:
    text = (ROOT / "Dockerfile").read_text()
    copied = re.findall(r"^COPY (\S+) ", text, flags=re.M)
    for source in copied:
        assert (ROOT / source).exists(), source
    # `tigrasp` imports every command's module to build its parser: the image needs each of their packages
    from cli import COMMANDS, GROUPS

    modules = [m for _, m, _ in COMMANDS] + [m for entries in GROUPS.values() for _, m, _ in entries]
    assert {m.split(".")[0] for m in modules} <= set(copied)
    cmd = json.loads(re.search(r"^CMD (\[.*\])$", text, flags=re.M).group(1))
    assert cmd[:2] == ["tigrasp", "serve"]
    build_parser().parse_args(cmd[1:])
