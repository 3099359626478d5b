"""API keys and roles: random secrets (256 bits) stored only as SHA-256; ``require(...)`` guards a route."""

from __future__ import annotations

import hashlib
import secrets
from collections.abc import Callable
from dataclasses import dataclass

from fastapi import Depends, Request
from fastapi.security import APIKeyHeader
from sqlalchemy import select, update

from db.models import ApiKey, utcnow
from db.session import Database
from server.errors import ApiError

KEY_PREFIX = "tg_"
_header = APIKeyHeader(name="X-API-Key", auto_error=False, description="an API key; its role sets the rights")


@dataclass(frozen=True)
class Caller:
    key_id: int
    name: str
    role: str


def new_secret() -> str:
    """A fresh key: 32 random bytes (256 bits of entropy), URL-safe."""
    return KEY_PREFIX + secrets.token_urlsafe(32)


def hash_key(secret: str) -> str:
    # The secret is random and long, so a fast hash suffices (no password stretching needed).
    return hashlib.sha256(secret.encode("utf-8", "surrogatepass")).hexdigest()


def install_admin_key(db: Database, secret: str) -> None:
    """Make ``secret`` (TIGRASP_ADMIN_KEY) a valid admin key; an earlier, different env key stops working."""
    digest = hash_key(secret)
    with db.write() as s:
        current = s.scalars(select(ApiKey).where(ApiKey.key_hash == digest)).first()
        s.execute(update(ApiKey).where(ApiKey.source == "env", ApiKey.key_hash != digest,
                                       ApiKey.revoked_at.is_(None)).values(revoked_at=utcnow()))
        if current is None:
            s.add(ApiKey(name="admin (TIGRASP_ADMIN_KEY)", role="admin", key_hash=digest, source="env"))
        elif current.revoked_at is not None or current.role != "admin":
            current.revoked_at, current.role = None, "admin"


def create_key(db: Database, name: str, role: str) -> tuple[ApiKey, str]:
    """A new key row and its secret (the only time the secret exists outside the caller)."""
    secret = new_secret()
    with db.write() as s:
        row = ApiKey(name=name, role=role, key_hash=hash_key(secret), source="api")
        s.add(row)
        s.flush()
    return row, secret


def authorize(request: Request, api_key: str | None, allowed: set[str]) -> Caller:
    """The caller of a key: valid (else 401 ``missing_api_key`` / ``invalid_api_key``) and of one of the
    ``allowed`` roles (else 403 ``forbidden``)."""
    if not api_key:
        raise ApiError(401, "missing_api_key", "send your API key in the X-API-Key header")
    db: Database = request.app.state.db
    with db.session() as s:
        row = s.scalars(select(ApiKey).where(ApiKey.key_hash == hash_key(api_key),
                                             ApiKey.revoked_at.is_(None))).first()
    if row is None:
        raise ApiError(401, "invalid_api_key", "the API key is unknown or was revoked")
    if row.role not in allowed:
        raise ApiError(403, "forbidden", f"role {row.role!r} may not do this; needs one of "
                       f"{sorted(allowed)}", {"role": row.role, "allowed": sorted(allowed)})
    return Caller(row.id, row.name, row.role)


def require(*roles: str) -> Callable[..., Caller]:
    """A dependency: the caller's key must be valid (else 401) and have one of ``roles`` (else 403)."""
    allowed = set(roles) | {"admin"}

    def dependency(request: Request, api_key: str | None = Depends(_header)) -> Caller:
        return authorize(request, api_key, allowed)

    dependency.allowed_roles = allowed  # type: ignore[attr-defined]
    return dependency


def authorize_route(request: Request) -> None:
    """Check the key of a request to a guarded route (``require``) as its dependency would. FastAPI decodes
    a JSON body before it runs any dependency, so a body that is not JSON would otherwise answer 400 before
    a missing key's 401 or a wrong role's 403."""
    route = request.scope.get("route")
    pending = list(getattr(getattr(route, "dependant", None), "dependencies", []))
    while pending:
        dependant = pending.pop()
        allowed = getattr(dependant.call, "allowed_roles", None)
        if allowed is not None:
            authorize(request, request.headers.get(_header.model.name), allowed)
        pending.extend(dependant.dependencies)
