"""``/v1/jobs/{id}/reviews`` (reviewer, admin): a person's verdict on one grasp of a finished job."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends
from sqlalchemy import select

from db.models import Job, Review
from server.auth import Caller, require
from server.deps import DB, JobId, job_or_404
from server.errors import ApiError
from server.schemas import ReviewIn, ReviewOut, iso

router = APIRouter(prefix="/v1/jobs/{job_id}/reviews", tags=["reviews"])
Reviewer = Annotated[Caller, Depends(require("reviewer"))]


def review_out(row: Review) -> ReviewOut:
    return ReviewOut(id=row.id, job_id=row.job_id, rank=row.rank, verdict=row.verdict, comment=row.comment,
                     reviewer=row.reviewer, created_at=iso(row.created_at))


def _n_grasps(job: Job) -> int:
    return len((job.result or {}).get("grasps", []))


@router.post("", status_code=201, response_model=ReviewOut,
             responses={409: {"description": "the job has not succeeded"}})
def create_review(job_id: JobId, body: ReviewIn, db: DB, caller: Reviewer) -> ReviewOut:
    with db.write() as s:
        job = job_or_404(s, job_id, caller)
        if job.status != "succeeded":
            raise ApiError(409, "job_not_finished", f"job {job_id} is {job.status}; review a succeeded job",
                           {"job_id": job_id, "status": job.status})
        if body.rank >= _n_grasps(job):
            raise ApiError(422, "invalid_rank", f"job {job_id} has {_n_grasps(job)} grasps; rank must be "
                           f"below that", {"rank": body.rank, "n_grasps": _n_grasps(job)})
        row = Review(job_id=job_id, rank=body.rank, verdict=body.verdict, comment=body.comment,
                     reviewer=caller.name, reviewer_key_id=caller.key_id)
        s.add(row)
        s.flush()
        return review_out(row)


@router.get("", response_model=list[ReviewOut])
def list_reviews(job_id: JobId, db: DB, caller: Reviewer) -> list[ReviewOut]:
    with db.session() as s:
        job_or_404(s, job_id, caller)
        return [review_out(r) for r in s.scalars(select(Review).where(Review.job_id == job_id)
                                                  .order_by(Review.id))]
