"""Carry a task function from a reference mesh to a reconstructed partial object.

Methods: ``icp`` (upright multi-yaw ICP with scales), ``cpd`` (non-rigid CPD from that alignment), ``fm`` (the
paper's functional map: WKS, orientation term, ZoomOut) and ``default`` (what measures best: see
``transfer_default``). Everything that depends on the reference alone lives in a ReferenceModel, computed once
and stored as bytes (np.savez of arrays + JSON metadata; no pickle).
"""

from __future__ import annotations

import io
import json
import time
from dataclasses import dataclass, field, fields, replace
from functools import cached_property

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from pipeline import baselines as bl
from pipeline import fmap
from pipeline.cloud import unit_vector
from pipeline.meshmap import closest_points, sample_surface, vertex_normals
from pipeline.nextview import arc_middle, turn_arc
from pipeline.request import Request, TransferError, prepare_request
from pipeline.selection import view_signatures
from pipeline.shapes import MIN_FACES, MeshError, working_mesh

FORMAT_VERSION = 2
METHODS = ("default", "fm", "icp", "cpd")
# Model selection in the default: a per-axis scale (one more parameter) or the warp (12 more) is kept only
# when it lowers the consistency score (score_pose) by this factor; a partial view can be fitted more closely
# by more freedom without being explained better.
ANISOTROPY_MARGIN = 0.9
WARP_MARGIN = 0.97
# When the camera saw empty space above the object's top, its height is measured: s_z is fixed at the
# observed height over the reference's (the tops correspond: a bottle's cap, a cup's rim), and the class's
# proportions need not be assumed, so s_xy has a loose prior around it (a pitcher is a mug drawn out
# upwards, a bottle with a neck a taller mustard bottle). Fitted freely, the scales follow the body, which
# outvotes a thin top: a cap was then left above the posed reference, without task value on its unseen side.
MEASURED_ANISOTROPY_SIGMA = 2.0
# metres: a reconstruction vertex further than SEEN_DISTANCE from every observed point is the reconstruction's
# guess; its task value fades out between these distances from the posed reference (see unmatched_weight)
SEEN_DISTANCE = 0.01
UNMATCHED_DISTANCE = (0.008, 0.016)
# What a view leaves open: the alignment is turned about the body's axis to the middle of the arc of turns
# whose consistency score stays within this factor of its own (a handle out of sight may be anywhere behind
# the body); YAW_SAMPLES of the reference's samples score each turn
YAW_TOLERANCE = 1.05
YAW_SAMPLES = 1000


@dataclass
class ReferenceModel:
    """Precomputation of one reference mesh (stored vertices (S, 3), faces (F, 3), object frame, metres).

    frame_R, frame_t: the upright canonical frame (x_c = R x + t). samples (P, 3) / sample_normals: an area-
    uniform surface sample in the canonical frame, sample_face (P,) / sample_bary (P, 3) locate it on the
    stored mesh. working_*: the closed, connected working remesh (canonical frame) with maps to/from the
    stored vertices; evals/evecs/mass: its unit-area LB spectrum; wks (W, n) its WKS. view_signatures
    (1 + D, Q): its shape distributions whole and as D virtual depth views see it (pipeline.selection), which
    choose between the references of a category.
    """

    vertices: np.ndarray
    faces: np.ndarray
    up: np.ndarray
    frame_R: np.ndarray
    frame_t: np.ndarray
    samples: np.ndarray
    sample_normals: np.ndarray
    sample_face: np.ndarray
    sample_bary: np.ndarray
    working_vertices: np.ndarray
    working_faces: np.ndarray
    to_working: sp.csr_matrix
    to_stored: sp.csr_matrix
    evals: np.ndarray
    evecs: np.ndarray
    mass: np.ndarray
    spectral_scale: float
    wks: np.ndarray
    view_signatures: np.ndarray
    meta: dict = field(default_factory=dict)

    @cached_property
    def yaw_samples(self) -> np.ndarray:
        """About YAW_SAMPLES of the samples (canonical frame), turned by centred_yaw."""
        return self.samples[:: max(1, len(self.samples) // YAW_SAMPLES)]

    @cached_property
    def yaw_axis(self) -> np.ndarray | None:
        """Where the body's vertical axis meets the canonical frame's ground plane (2,), which centred_yaw
        turns the posed reference about; None when the reference looks the same turned about it (a cup, an
        apple: baselines.turn_symmetric). Computed once per model, not stored in its bytes."""
        axis = bl.body_axis(self.samples)
        return None if bl.turn_symmetric(self.yaw_samples, axis) else axis

    @property
    def frame(self) -> bl.Frame:
        return bl.Frame(self.frame_R, self.frame_t)

    @property
    def spectrum(self) -> fmap.Spectrum:
        return fmap.Spectrum(self.working_vertices * self.spectral_scale, self.working_faces, self.evals,
                             self.evecs, self.mass, self.spectral_scale)

    def sample_values(self, values: np.ndarray) -> np.ndarray:
        """Stored-vertex values (S,) read at the samples (P,)."""
        return np.einsum("pk,pk...->p...", self.sample_bary, values[self.faces[self.sample_face]])

    def to_bytes(self) -> bytes:
        arrays, meta = {}, {"format_version": FORMAT_VERSION, "meta": self.meta, "sparse": []}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "meta":
                continue
            if sp.issparse(value):
                csr = sp.csr_matrix(value)
                arrays.update({f"{f.name}.data": csr.data, f"{f.name}.indices": csr.indices,
                               f"{f.name}.indptr": csr.indptr, f"{f.name}.shape": np.array(csr.shape)})
                meta["sparse"].append(f.name)
            else:
                arrays[f.name] = np.asarray(value)
        arrays["__meta__"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
        buffer = io.BytesIO()
        np.savez(buffer, **arrays)
        return buffer.getvalue()

    @classmethod
    def from_bytes(cls, data: bytes) -> ReferenceModel:
        try:
            with np.load(io.BytesIO(data), allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
            meta = json.loads(arrays.pop("__meta__").tobytes().decode())
        except Exception as exc:  # a corrupt or foreign blob
            raise TransferError(f"not a stored reference model: {exc}", "invalid_reference_model") from exc
        if meta.get("format_version") != FORMAT_VERSION:
            raise TransferError(f"reference model format {meta.get('format_version')} is not "
                                f"{FORMAT_VERSION}: prepare the reference again", "stale_reference_model")
        kwargs: dict = {"meta": meta["meta"]}
        for f in fields(cls):
            if f.name == "meta":
                continue
            if f.name in meta["sparse"]:
                shape = tuple(int(s) for s in arrays[f"{f.name}.shape"])
                kwargs[f.name] = sp.csr_matrix((arrays[f"{f.name}.data"], arrays[f"{f.name}.indices"],
                                                arrays[f"{f.name}.indptr"]), shape=shape)
            else:
                value = arrays[f.name]
                kwargs[f.name] = float(value) if value.ndim == 0 else value
        return cls(**kwargs)


@dataclass
class TransferResult:
    """values (M,) in [0, 1] on the target's vertices; method; diagnostics (timings, alignment scores);
    posed (S, 3): the reference's stored vertices where the alignment put them, in the target's frame (where
    the reference's parts should be, seen or not), None for the functional map, which has no pose."""

    values: np.ndarray
    method: str
    diagnostics: dict = field(default_factory=dict)
    posed: np.ndarray | None = None


def prepare_reference(vertices: np.ndarray, faces: np.ndarray, up=(0, 0, 1), n_samples: int = 3000,
                      n_working: int = 3000, fm_params: fmap.FMParams | None = None) -> ReferenceModel:
    """Everything the transfer needs from the reference alone. vertices (S, 3), faces (F, 3) in the object
    frame (metres); up (3,): the object's up axis in that frame. Raises MeshError for unusable meshes."""
    t0 = time.perf_counter()
    vertices = np.asarray(vertices, float)
    faces = np.asarray(faces, np.int64)
    up = np.asarray(up, float)
    if up.shape != (3,) or not np.isfinite(up).all() or np.abs(up).max() < 1e-9:
        raise MeshError(f"up must be a non-zero 3-vector, got {up.tolist()}", "invalid_up")
    if len(faces) < MIN_FACES:
        raise MeshError(f"the reference mesh needs at least {MIN_FACES} faces", "degenerate_mesh")
    up = unit_vector(up)
    frame = bl.Frame.upright(vertices, up)
    canonical = frame.to_canonical(vertices)
    samples, face, bary = sample_surface(canonical, faces, n_samples)
    normals = vertex_normals(canonical, faces)
    sample_normals = (normals[faces[face]] * bary[:, :, None]).sum(1)
    sample_normals /= np.maximum(np.linalg.norm(sample_normals, axis=1, keepdims=True), 1e-12)
    t1 = time.perf_counter()
    work = working_mesh(canonical, faces, n_working)
    t2 = time.perf_counter()
    params = fm_params or fmap.FMParams()
    spec = fmap.spectrum(work.vertices, work.faces, params.k_spectrum)
    t3 = time.perf_counter()
    signatures = view_signatures(canonical, faces, samples)
    t4 = time.perf_counter()
    height = np.ptp(canonical[:, 2])
    return ReferenceModel(
        vertices=vertices, faces=faces, up=up, frame_R=frame.R, frame_t=frame.t, samples=samples,
        sample_normals=sample_normals, sample_face=face, sample_bary=bary, working_vertices=work.vertices,
        working_faces=work.faces, to_working=work.to_working, to_stored=work.to_stored, evals=spec.evals,
        evecs=spec.evecs, mass=spec.mass, spectral_scale=spec.scale, wks=fmap.wks(spec, params.n_wks),
        view_signatures=signatures,
        meta={"n_stored": len(vertices), "n_working": len(work.vertices), "delta": work.delta,
              "height": float(height), "seconds": {"samples": t1 - t0, "working_mesh": t2 - t1,
                                                   "spectrum": t3 - t2, "view_signatures": t4 - t3}})


# ----------------------------------------------------------------------------------------------------------
# methods
# ----------------------------------------------------------------------------------------------------------

def transfer(reference: ReferenceModel, values: np.ndarray, target, observed_points: np.ndarray,
             support_plane=None, method: str = "default", *, viewpoint=None, up=None,
             scale: bool = True, cache: dict | None = None, free=None) -> TransferResult:
    """Carry ``values`` (S,) on the reference's stored vertices to the target's vertices; (S, T) carries T
    task functions at once with one alignment.

    target: Reconstruction-like (vertices (M, 3), faces (F, 3)) in the cloud frame; observed_points (N, 3):
    the observed cloud in that frame; support_plane (4,) or None; viewpoint (3,): the camera, which makes
    seen-free space usable to choose between poses (free: a freespace.SeenSpace of several views, in the
    cloud frame, instead); up: gravity when there is no support plane; scale:
    estimate the reference-to-target scale (class transfer; set False for the object itself). Returns values
    (M,) or (M, T) in [0, 1]. cache: a dict kept by the caller for one target and observation: the upright
    request, the alignments (per reference and scale mode) and the target's spectrum are computed once and
    shared by the methods (an evaluation runs four methods on one view).
    """
    if method not in METHODS:
        raise TransferError(f"method must be one of {', '.join(METHODS)}, got {method!r}", "invalid_method")
    values = np.asarray(values, float)
    if values.ndim not in (1, 2) or len(values) != len(reference.vertices) or not np.isfinite(values).all():
        raise TransferError(f"values must be finite, one entry (or one row, for several tasks at once) per "
                            f"stored vertex ({len(reference.vertices)}), got shape {values.shape}",
                            "invalid_values")
    t0, c0 = time.perf_counter(), time.process_time()
    cache = {} if cache is None else cache
    if "request" not in cache:
        cache["request"] = prepare_request(target, observed_points, support_plane, up, viewpoint, free=free)
    run = {"default": transfer_default, "fm": transfer_fm, "icp": transfer_icp, "cpd": transfer_cpd}[method]
    request = cache["request"]
    g, diagnostics = run(reference, values, request, scale, cache)
    posed = diagnostics.pop("posed", None)
    diagnostics["seconds"] = time.perf_counter() - t0
    diagnostics["cpu_seconds"] = time.process_time() - c0  # what a busy machine's wall time hides
    return TransferResult(np.clip(g, 0.0, 1.0), method, diagnostics,
                          None if posed is None else request.frame.from_canonical(posed))


def _align(reference: ReferenceModel, request: Request, scale: bool, cache: dict, anisotropic: bool = True,
           anisotropy_sigma: float = bl.AlignParams.anisotropy_sigma,
           fixed_height: bool = False) -> bl.Alignment:
    """The upright alignment; baselines use one scale factor (anisotropic=False), the default one per axis."""
    key = ("alignment", id(reference), scale, anisotropic and scale, anisotropy_sigma, fixed_height and scale)
    if key not in cache:
        params = bl.AlignParams(anisotropic=anisotropic, anisotropy_sigma=anisotropy_sigma,
                                fixed_height=fixed_height)
        cache[key] = bl.align(reference.samples, reference.sample_normals, request.observed, request.vertices,
                              scale, params, request.free_clearance)
    return cache[key]


def read_through_pose(reference: ReferenceModel, values: np.ndarray, pose: bl.Pose,
                      points: np.ndarray) -> np.ndarray:
    """Values (q,) of the reference surface at the points (q, 3, request-canonical) carried by the pose."""
    ref_canonical = reference.frame.to_canonical(reference.vertices)
    face, bary, _ = closest_points(ref_canonical, reference.faces, pose.to_reference(points))
    return np.einsum("qk,qk...->q...", bary, values[reference.faces[face]])


def _alignment_diagnostics(alignment: bl.Alignment, reference: ReferenceModel) -> dict:
    """The alignment's figures, and "posed": the stored vertices (S, 3) it carries into the request."""
    pose = alignment.pose
    return {"yaw_deg": float(np.degrees(pose.theta) % 360), "scale": pose.scale.tolist(),
            "score": alignment.score, **{f"score_{k}": v for k, v in alignment.terms.items()},
            "posed": pose.to_request(reference.frame.to_canonical(reference.vertices))}


def transfer_icp(reference: ReferenceModel, values: np.ndarray, request: Request, scale: bool,
                 cache: dict) -> tuple:
    alignment = _align(reference, request, scale, cache, anisotropic=False)
    g = read_through_pose(reference, values, alignment.pose, request.vertices)
    return g, _alignment_diagnostics(alignment, reference)


def transfer_cpd(reference: ReferenceModel, values: np.ndarray, request: Request, scale: bool,
                 cache: dict) -> tuple:
    alignment = _align(reference, request, scale, cache, anisotropic=False)
    rng = np.random.default_rng(0)
    src = rng.permutation(len(reference.samples))[:300]
    tgt = request.vertices[rng.permutation(len(request.vertices))[:400]]
    deformed = bl.cpd_deform(alignment.pose.to_request(reference.samples[src]), tgt)
    g = _idw(deformed, reference.sample_values(values)[src], request.vertices)
    return g, _alignment_diagnostics(alignment, reference)


def _idw(points: np.ndarray, point_values: np.ndarray, query: np.ndarray, k: int = 4) -> np.ndarray:
    """Inverse-distance weighted values (q,) at query (q, 3) from k of the points (P, 3) with values (P,)."""
    d, j = cKDTree(points).query(query, k=k)
    w = 1.0 / np.maximum(d, 1e-6) ** 2
    w /= w.sum(1, keepdims=True)
    return np.einsum("qk,qk...->q...", w, point_values[j])


def transfer_fm(reference: ReferenceModel, values: np.ndarray, request: Request, scale: bool,
                cache: dict) -> tuple:
    """The paper's transfer: WKS descriptors, orientation term, ZoomOut, point-to-point map (scale-free)."""
    from pipeline.meshmap import barycentric_map
    from pipeline.shapes import decimate

    params = fmap.FMParams()
    t0 = time.perf_counter()
    if "target_spectrum" not in cache:
        wv, wf = decimate(request.vertices, request.faces, len(reference.working_vertices))
        target = fmap.spectrum(wv, wf, params.k_spectrum)
        cache["target_spectrum"] = (target, fmap.wks(target, params.n_wks),
                                    barycentric_map(wv, wf, request.vertices))
    target, target_wks, to_vertices = cache["target_spectrum"]
    t1 = time.perf_counter()
    step = params.wks_step
    p2p, _ = fmap.functional_map(reference.spectrum, target, reference.wks[:, ::step], target_wks[:, ::step],
                                 params)
    g = to_vertices @ (reference.to_working @ values)[p2p]
    return g, {"seconds_target_spectrum": t1 - t0, "seconds_map": time.perf_counter() - t1}


def transfer_default(reference: ReferenceModel, values: np.ndarray, request: Request, scale: bool,
                     cache: dict) -> tuple:
    """Upright multi-start ICP; between two objects (scale) both the one-scale and the per-axis alignment are
    made and the more consistent one (score_pose) is kept; when the height was seen, both have s_z fixed by
    it (MEASURED_ANISOTROPY_SIGMA). Then the cylinder warp along gravity, kept when it explains the request
    better still. Unseen surface that the posed reference does not explain gets no value
    (unmatched_weight)."""
    from pipeline.warp import fit_warp

    if scale and request.height_seen():  # the height is measured, so s_z is known; the proportions are not
        kinds = ({"anisotropic": False, "fixed_height": True},
                 {"fixed_height": True, "anisotropy_sigma": MEASURED_ANISOTROPY_SIGMA})
    else:
        kinds = ({"anisotropic": False}, {}) if scale else ({},)
    candidates = [_align(reference, request, scale, cache, **kind) for kind in kinds]
    alignment = candidates[-1]
    if scale and candidates[1].score > ANISOTROPY_MARGIN * candidates[0].score:
        alignment = candidates[0]  # the second scale must earn its place: ambiguous views keep one scale
    alignment, turn, spread = centred_yaw(alignment, reference, request)
    diagnostics = _alignment_diagnostics(alignment, reference)
    diagnostics["alignment_scores"] = [c.score for c in candidates]
    diagnostics.update(yaw_turn_deg=turn, yaw_spread_deg=spread)
    pose = alignment.pose
    stored = diagnostics["posed"]
    if scale:
        posed = pose.to_request(reference.samples)
        normals = pose.normals_to_request(reference.sample_normals)
        rng = np.random.default_rng(0)
        rec = request.vertices[rng.permutation(len(request.vertices))[:600]]
        warp = fit_warp(posed, normals, pose.t, request.observed, rec)
        score, _ = bl.score_points(warp.apply(posed), request.observed, request.vertex_tree,
                                   request.free_clearance, bl.AlignParams())
        diagnostics.update({"warp_score": score, "warp_a": warp.a.tolist(), "warp_b": warp.b.tolist()})
        if score < WARP_MARGIN * alignment.score:
            stored = diagnostics["posed"] = warp.apply(stored)
            diagnostics["warped"] = True
    face, bary, distance = closest_points(stored, reference.faces, request.vertices)
    g = np.einsum("qk,qk...->q...", bary, values[reference.faces[face]])
    support = unmatched_weight(distance, request)
    diagnostics["unmatched_fraction"] = float((support < 0.5).mean())
    return g * (support if g.ndim == 1 else support[:, None]), diagnostics


def centred_yaw(alignment: bl.Alignment, reference: ReferenceModel, request: Request) -> tuple:
    """The alignment turned about the posed reference's body axis (baselines.body_axis) to the middle of the
    arc of turns that explain the request as well (score within YAW_TOLERANCE of the alignment's), the turn
    in degrees, and the half-width of that arc in degrees (180 when every turn does; 0 when none but the
    alignment's own). A seen handle or an oval body allows no turn; a handle behind the body allows the arc
    where it stays out of sight, and the multi-start search stops anywhere on it. A reference that looks the
    same from every side (ReferenceModel.yaw_axis is None) is left as it is, with no arc: its arc is the
    score's noise, and no turn changes where its parts are."""
    if reference.yaw_axis is None:
        return alignment, 0.0, 0.0
    pose, params = alignment.pose, bl.AlignParams()
    rec_tree = request.vertex_tree

    def score(posed: np.ndarray) -> float:
        return bl.score_points(posed, request.observed, rec_tree, request.free_clearance, params)[0]

    posed = pose.to_request(reference.yaw_samples)
    axis = pose.to_request(np.r_[reference.yaw_axis, 0.0][None])[0]
    limit = YAW_TOLERANCE * score(posed)
    arc = turn_arc(posed, axis, np.array([0.0, 0.0, 1.0]), lambda p: score(p) <= limit)
    spread = 0.0 if arc is None else 0.5 * (arc[1] - arc[0])
    turn = arc_middle(arc)
    if turn == 0.0:
        return alignment, 0.0, spread
    turned = pose.turned(axis[:2], turn)
    total, terms = bl.score_pose(turned, request.observed, reference.samples, rec_tree,
                                 request.free_clearance, params)
    return replace(alignment, pose=turned, score=total, terms=terms), turn, spread


def unmatched_weight(distance: np.ndarray, request: Request) -> np.ndarray:
    """Weights (M,) in [0, 1] for the target's vertices: 0 where the reconstruction has surface that the posed
    reference has no counterpart for (``distance`` (M,) metres from it, beyond UNMATCHED_DISTANCE) and that no
    observed point backs (further than SEEN_DISTANCE): the reconstruction's guess about the unseen side (a
    handle's mirrored twin, a closed-over opening) carries no task value. Seen surface keeps its value
    however far it is from the reference: it is real, and the class may differ there."""
    unseen = cKDTree(request.observed).query(request.vertices)[0] > SEEN_DISTANCE
    lo, hi = UNMATCHED_DISTANCE
    return np.where(unseen, np.clip((hi - distance) / (hi - lo), 0.0, 1.0), 1.0)
