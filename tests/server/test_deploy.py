"""docker-compose.yml and Dockerfile, checked without a container engine: services, commands that the CLI
accepts, environment that the settings accept, files that the image copies."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest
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


# glibc and the GCC runtime: in every Debian image, the slim base included
BASE_LIBRARIES = ("ld-linux", "libc.so", "libm.so", "libgcc_s.so", "libstdc++.so", "libpthread.so",
                  "libdl.so")


def _needed(library: Path) -> set[str]:
    dynamic = subprocess.run(["readelf", "-d", str(library)], capture_output=True, text=True, check=True)
    return set(re.findall(r"\(NEEDED\)\s+Shared library: \[(.+?)\]", dynamic.stdout))


@pytest.mark.skipif(not all(shutil.which(t) for t in ("readelf", "dpkg", "apt-cache")), reason="not Debian")
def test_the_image_installs_every_library_open3d_loads() -> None:
    """The shared libraries Open3D's own modules load, outside glibc and what its wheel bundles, come from
    the Dockerfile's apt packages or their dependencies (before: libEGL came with chromium here, which the
    image does not install, and every job that reached Open3D failed in a container)."""
    import open3d

    package = Path(open3d.__file__).parent
    libraries = [*package.glob("libOpen3D.so*"), *package.glob("pybind*.so"), *package.glob("cpu/pybind*.so")]
    assert libraries
    bundled = {p.name for p in package.rglob("*.so*")}
    needed = set().union(*map(_needed, libraries)) - bundled
    needed = {name for name in needed if not name.startswith(BASE_LIBRARIES)}
    installed = re.search(r"apt-get install -y --no-install-recommends ([^\\&\n]+)",
                          (ROOT / "Dockerfile").read_text()).group(1).split()
    # apt is in the base image (the Dockerfile runs apt-get), and with it its dependencies
    tree = subprocess.run(["apt-cache", "depends", "--recurse", "--no-recommends", "--no-suggests",
                           "--no-conflicts", "--no-breaks", "--no-replaces", "--no-enhances", "apt",
                           *installed],
                          capture_output=True, text=True, check=True).stdout
    brought = {line.split(":")[0] for line in tree.splitlines() if line and not line.startswith(" ")}
    for name in needed:
        owner = subprocess.run(["dpkg", "-S", name], capture_output=True, text=True)
        assert owner.returncode == 0, f"{name}: no Debian package here provides it"
        packages = {line.split(":")[0] for line in owner.stdout.splitlines()}
        assert packages & brought, f"{name} ({', '.join(sorted(packages))}): not installed by the Dockerfile"
