"""Python client of the tigrasp REST API v1 (see API.md).

    from client import TigraspClient
    with TigraspClient("http://127.0.0.1:8000", api_key) as api:
        result = api.plan(points, task="pour", category="bottle", frame_id="base_link",
                          params={"support_plane": [0, 0, 1, 0]})
        best = result.grasps[0]          # best.position (3,), best.orientation (x, y, z, w), best.width
"""

from client.api import TigraspClient
from client.models import (
    ARTIFACTS,
    ApiError,
    Event,
    Grasp,
    Health,
    Identity,
    Job,
    JobError,
    Key,
    ObjectInfo,
    Result,
    Review,
    Task,
)

__all__ = ["ARTIFACTS", "TigraspClient", "ApiError", "Event", "Grasp", "Health", "Identity", "Job",
           "JobError", "Key", "ObjectInfo", "Result", "Review", "Task"]
