"""``/v1/keys`` (admin): create (the secret is shown once), list without secrets, revoke; ``/v1/me`` (any
role): the calling key's id, name and role."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Path, Response
from sqlalchemy import select

from db.models import ApiKey, utcnow
from server import auth
from server.auth import Caller, require
from server.deps import DB
from server.errors import ApiError
from server.schemas import KeyCreated, KeyIn, KeyOut, Me, iso

router = APIRouter(tags=["keys"])
Admin = Annotated[Caller, Depends(require("admin"))]
Anyone = Annotated[Caller, Depends(require("annotator", "reviewer", "robot"))]


def _out(row: ApiKey) -> KeyOut:
    return KeyOut(id=row.id, name=row.name, role=row.role, created_at=iso(row.created_at))


@router.post("/v1/keys", status_code=201, response_model=KeyCreated)
def create_key(body: KeyIn, db: DB, _: Admin) -> KeyCreated:
    row, secret = auth.create_key(db, body.name, body.role)
    return KeyCreated(**_out(row).model_dump(), key=secret)


@router.get("/v1/keys", response_model=list[KeyOut])
def list_keys(db: DB, _: Admin) -> list[KeyOut]:
    with db.session() as s:
        rows = s.scalars(select(ApiKey).where(ApiKey.revoked_at.is_(None)).order_by(ApiKey.id))
        return [_out(r) for r in rows]


@router.delete("/v1/keys/{key_id}", status_code=204, response_class=Response)
def delete_key(key_id: Annotated[int, Path(ge=1, le=2_147_483_647)], db: DB, _: Admin) -> Response:
    with db.write() as s:
        row = s.get(ApiKey, key_id)
        if row is None or row.revoked_at is not None:
            raise ApiError(404, "key_not_found", f"no active key with id {key_id}", {"key_id": key_id})
        row.revoked_at = utcnow()
    return Response(status_code=204)


@router.get("/v1/me", response_model=Me)
def who_am_i(caller: Anyone) -> Me:
    """The calling key's identity and role (any valid key; 401 without one)."""
    return Me(id=caller.key_id, name=caller.name, role=caller.role)
