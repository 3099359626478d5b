"""``/v1/objects``: reference objects (write: annotator; read: every role; delete: admin)."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Depends, File, Form, Query, Request, Response, UploadFile
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from db.models import RefObject
from server.auth import Caller, require
from server.deps import DB, ObjectId, object_or_404
from server.errors import ApiError
from server.schemas import MeshJson, ObjectOut, iso
from server.services import meshes
from server.services.tasks import active_versions

router = APIRouter(prefix="/v1/objects", tags=["objects"])
Reader = Annotated[Caller, Depends(require("annotator", "reviewer", "robot"))]
Writer = Annotated[Caller, Depends(require("annotator"))]
Admin = Annotated[Caller, Depends(require("admin"))]


def object_out(session: Session, obj: RefObject) -> ObjectOut:
    return ObjectOut(
        id=obj.id, name=obj.name, category=obj.category, n_vertices=obj.n_vertices, n_faces=obj.n_faces,
        bbox_min=obj.bbox_min, bbox_max=obj.bbox_max, area=obj.area, watertight=obj.watertight,
        source=obj.source, tasks=[t.task for t in active_versions(session, obj.id)],
        created_at=iso(obj.created_at), up=list(obj.up),
    )


def _form_text(value: str, field: str, max_length: int) -> str:
    value = value.strip()
    if not value or len(value) > max_length or "\x00" in value:
        raise ApiError(422, "validation_error", f"{field} must be 1 to {max_length} characters (no NUL)",
                       {"field": field})
    return value


@router.post("", status_code=201, response_model=ObjectOut,
             responses={409: {"description": "an object of that name exists"},
                        415: {"description": "unsupported file format"}})
def create_object(
    request: Request, db: DB, _: Writer,
    file: Annotated[UploadFile, File(description="mesh (.obj .ply .stl .off .glb) or full cloud "
                                                 "(.ply .pcd .npy .xyz)")],
    name: Annotated[str, Form(description="unique name")],
    category: Annotated[str, Form(description="class, e.g. bottle")],
    units: Annotated[Literal["m", "cm", "mm", "in"], Form(description="the file's unit (in: inches)")] = "m",
    up: Annotated[str | None, Form(description="the object's up axis in its frame; default +Y for a glTF "
                                               "(.glb), whose specification makes it Y-up, else +Z")] = None,
) -> ObjectOut:
    name = _form_text(name, "name", 200)
    category = _form_text(category, "category", 100)
    up_axis = None if up is None else meshes.parse_up(up)
    with db.session() as s:
        if s.scalar(select(RefObject.id).where(RefObject.name == name)) is not None:
            raise ApiError(409, "object_exists", f"an object named {name!r} exists; choose another name",
                           {"name": name})
    filename = file.filename or ""
    data = file.file.read()
    vertices, faces, source = meshes.ingest(data, filename or None, units)
    if up_axis is None:
        up_axis = meshes.default_up(data, filename or None)
    obj = meshes.new_object(name, category, vertices, faces, up_axis, source, filename)
    try:
        with db.write() as s:
            s.add(obj)
    except IntegrityError as exc:  # a concurrent upload took the name
        raise ApiError(409, "object_exists", f"an object named {name!r} exists; choose another name",
                       {"name": name}) from exc
    request.app.state.runner.prepare(obj.id)  # spectral data ready before the first grasp request
    with db.session() as s:
        return object_out(s, s.get(RefObject, obj.id))


@router.get("", response_model=list[ObjectOut])
def list_objects(db: DB, _: Reader,
                 category: Annotated[str | None, Query(max_length=100)] = None) -> list[ObjectOut]:
    with db.session() as s:
        query = select(RefObject).order_by(RefObject.id)
        if category is not None:
            query = query.where(RefObject.category == category.replace("\x00", ""))
        return [object_out(s, o) for o in s.scalars(query)]


@router.get("/{object_id}", response_model=ObjectOut)
def get_object(object_id: ObjectId, db: DB, _: Reader) -> ObjectOut:
    with db.session() as s:
        return object_out(s, object_or_404(s, object_id))


@router.get("/{object_id}/mesh", response_model=MeshJson,
            responses={200: {"content": {"application/octet-stream": {}, "text/plain": {}}}})
def get_mesh(object_id: ObjectId, db: DB, _: Reader,
             format: Literal["ply", "obj", "json"] = "ply") -> Response:
    with db.session() as s:
        obj = object_or_404(s, object_id)
        vertices, faces = meshes.mesh_arrays(obj)
    body, media_type = meshes.export(vertices, faces, format)
    disposition = f'attachment; filename="object_{object_id}.{format}"'
    headers = {} if format == "json" else {"Content-Disposition": disposition}
    return Response(body, media_type=media_type, headers=headers)


@router.delete("/{object_id}", status_code=204, response_class=Response)
def delete_object(object_id: ObjectId, db: DB, _: Admin) -> Response:
    with db.write() as s:
        s.delete(object_or_404(s, object_id))
    return Response(status_code=204)
