"""Helpers of the service tests: real servers over HTTP (server.embedded), a fresh PostgreSQL schema, and a
synthetic reference (a closed cylinder, 12 cm tall) with a task and its partial view."""

from __future__ import annotations

import shutil
import sys
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from sqlalchemy import create_engine, text

from client import TigraspClient
from pipeline.refine import subdivide_long_edges
from pipeline.shapes import MAX_EDGE
from server.embedded import serve_in_thread
from server.settings import Settings

PG_BASE = "postgresql+psycopg://postgres@127.0.0.1:5432/test"
TIGRASP = shutil.which("tigrasp") or str(Path(sys.executable).with_name("tigrasp"))  # the CLI
REDIS_URL = "redis://127.0.0.1:6379/0"


@dataclass
class Live:
    url: str
    admin_key: str
    settings: Settings


@contextmanager
def live_server(**overrides: object) -> Iterator[Live]:
    """A server with a fresh admin key (TIGRASP_ADMIN_KEY) and the given settings."""
    admin = "test-admin-" + uuid.uuid4().hex
    settings = Settings(admin_key=admin, **overrides)
    with serve_in_thread(settings) as url:
        yield Live(url, admin, settings)


@contextmanager
def pg_schema() -> Iterator[str]:
    """A database URL for a fresh schema in the PostgreSQL ``test`` database, dropped afterwards."""
    name = "tg_" + uuid.uuid4().hex[:12]
    engine = create_engine(PG_BASE, isolation_level="AUTOCOMMIT")
    with engine.connect() as c:
        c.execute(text(f"CREATE SCHEMA {name}"))
    try:
        yield f"{PG_BASE}?options=-csearch_path%3D{name}"
    finally:
        with engine.connect() as c:
            c.execute(text(f"DROP SCHEMA {name} CASCADE"))
        engine.dispose()


RADIUS, HEIGHT = 0.025, 0.12  # a slim bottle: every gripper of the pipeline can close around it


def cylinder() -> trimesh.Trimesh:
    """A closed bottle-like cylinder (r = 2.5 cm, h = 12 cm) standing on z = 0, refined as a stored mesh is
    (pipeline.shapes: no face with two edges over MAX_EDGE), so it is stored as sent; about 3,000 vertices."""
    base = trimesh.creation.cylinder(radius=RADIUS, height=HEIGHT, sections=40)
    mesh = trimesh.Trimesh(*subdivide_long_edges(base.vertices, base.faces, MAX_EDGE), process=False)
    mesh.apply_translation([0.0, 0.0, HEIGHT / 2])
    return mesh


def partial_view(n: int = 150, seed: int = 0) -> np.ndarray:
    """Points (n, 3) of the cylinder's side facing +x, as a camera at +x would see them (0.3 mm noise)."""
    rng = np.random.default_rng(seed)
    theta = rng.uniform(-0.45 * np.pi, 0.45 * np.pi, n)
    z = rng.uniform(0.004, HEIGHT, n)
    side = np.stack([RADIUS * np.cos(theta), RADIUS * np.sin(theta), z], axis=1)
    return side + rng.normal(0, 3e-4, side.shape)


def middle_band(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    """Task annotation: 60 surface points, value 1 on the middle band (4 to 9 cm high), else 0; none within
    1 cm of the band's edges, where two points a few mm apart would contradict each other."""
    rng = np.random.default_rng(1)
    z = mesh.vertices[:, 2]
    clear = np.flatnonzero((np.abs(z - 0.04) > 0.01) & (np.abs(z - 0.09) > 0.01))
    points = mesh.vertices[rng.choice(clear, 60, replace=False)]
    return points, ((points[:, 2] > 0.04) & (points[:, 2] < 0.09)).astype(float)


PLAN = {"support_plane": [0.0, 0.0, 1.0, 0.0], "max_grasps": 5}


class World:
    """A server with keys of every role, one reference object ('cylinder', category 'bottle', task 'pour')."""

    def __init__(self, url: str, admin_key: str) -> None:
        self.url = url
        self.admin = TigraspClient(url, admin_key)
        self.keys = {role: self.admin.create_key(f"test {role}", role) for role in
                     ("annotator", "reviewer", "robot")}
        self.annotator = self.client("annotator")
        self.reviewer = self.client("reviewer")
        self.robot = self.client("robot")
        mesh = cylinder()
        self.object = self.annotator.upload_object(mesh.export(file_type="ply"), "cylinder", "bottle",
                                                   filename="cylinder.ply")
        points, values = middle_band(mesh)
        self.task = self.annotator.put_task(self.object.id, "pour", points, values, description="middle")
        self.cloud = partial_view()

    def client(self, role: str) -> TigraspClient:
        return TigraspClient(self.url, self.keys[role].key)
