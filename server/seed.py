"""Demo content: the dataset's reference objects (role == "reference") and their task definitions, loaded
into an empty database (what ``make run`` / ``tigrasp serve --demo`` do)."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
from sqlalchemy import func, select

from db.models import RefObject, TaskVersion
from db.session import Database
from server.services import meshes, tasks

log = logging.getLogger("tigrasp.server")
DATASET = Path(__file__).resolve().parent.parent / "data" / "dataset"


def reference_records(root: Path = DATASET) -> list[dict]:
    """The JSON records of the dataset's reference objects, by name."""
    records = [json.loads(p.read_text()) for p in sorted(Path(root).glob("*.json")) if p.name != "index.json"]
    return [r for r in records if r.get("role") == "reference"]


def load_demo(db: Database, root: Path = DATASET, precompute: bool = False) -> list[str]:
    """Store every reference object of the dataset with its tasks, if the database holds no object yet.

    precompute: also fill the reference cache (spectral basis, descriptors) so first requests are fast.
    Returns the names stored (empty when the database was not empty).
    """
    with db.session() as s:
        if s.scalar(select(func.count()).select_from(RefObject)):
            return []
    stored = []
    for record in reference_records(root):
        path = Path(root) / record["mesh"]
        vertices, faces, source = meshes.ingest(path.read_bytes(), path.name, "m")
        up = np.asarray(record.get("frame", {}).get("up", [0, 0, 1]), float)
        obj = meshes.new_object(record["object"], record["class"], vertices, faces, up / np.linalg.norm(up),
                                source, path.name)
        rows = []
        for name, definition in sorted(record.get("tasks", {}).items()):
            points = np.asarray(definition["points"], float)
            values = np.asarray(definition["values"], float)
            g, ell, fraction = tasks.compute(vertices, faces, points, values, definition.get("lengthscale"))
            rows.append(TaskVersion(task=name, version=1, points=points.tolist(), values=values.tolist(),
                                    lengthscale=ell, description=f"dataset definition ({len(points)} points)",
                                    vertex_values=tasks.encode_values(g), graspable_fraction=fraction))
        obj.tasks = rows
        stored.append((obj, vertices, faces))
    with db.write() as s:  # all or none: a start interrupted half-way must not leave a partial demo for good
        s.add_all([obj for obj, _, _ in stored])
    for obj, vertices, faces in stored:
        log.info("demo: stored %s (%s, %d vertices, tasks %s)", obj.name, obj.category, len(vertices),
                 ", ".join(t.task for t in obj.tasks))
        if precompute:
            from server.jobs.execute import reference_model

            reference_model(db, obj.mesh_hash, vertices, faces, obj.up)
    return [obj.name for obj, _, _ in stored]
