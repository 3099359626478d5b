"""Fixtures of the service tests (helpers live in tigrasp_live)."""

from __future__ import annotations

import pytest
import trimesh
from tigrasp_live import cylinder


@pytest.fixture(scope="module")
def mesh() -> trimesh.Trimesh:
    return cylinder()
