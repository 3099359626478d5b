"""Procedural class instances for ``tigrasp eval novel``: bottles, mugs, tapered cups and round fruit that
are not in the dataset, with their task parts defined geometrically as the dataset README's "Classes and
tasks" says (bottle: pour = middle of the body, open = cap, handover = lower body; mug: drink = handle,
handover = body opposite the handle, stack = rim, store = lower body; cup: stack = rim, handover = body;
round fruit: handover = top half, stack = equator band).

Every generator takes a numpy Generator and returns an ``Instance``: a closed trimesh in metres, standing on
z = 0 with +z up, its axis on the z axis (a mug's handle towards +x), subdivided so that no edge is longer
than 4 mm (the part masks are per vertex, and part success is judged within 1 cm of a part vertex).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.spatial import cKDTree

CLASSES = ("bottle", "mug", "cup", "fruit")
TASKS = {"bottle": ("pour", "open", "handover"), "mug": ("drink", "handover", "stack", "store"),
         "cup": ("stack", "handover"), "fruit": ("handover", "stack")}
MAX_EDGE = 0.004  # metres


@dataclass
class Instance:
    """A generated object. mesh: closed, metres, on z = 0; regions: task -> (V,) bool per mesh vertex;
    params: the drawn dimensions (metres) and variant flags, for the report."""

    name: str
    category: str
    mesh: trimesh.Trimesh
    regions: dict[str, np.ndarray]
    params: dict = field(default_factory=dict)

    def region(self, task: str) -> np.ndarray:
        """The task's true part (V,) bool (bench.dataset.DatasetObject's interface, for part_graspable)."""
        return self.regions[task]


# ----------------------------------------------------------------------------------------------------------
# geometry helpers
# ----------------------------------------------------------------------------------------------------------

def superellipse(n: int, p: float) -> np.ndarray:
    """(n, 2) points of the unit superellipse |x|^p + |y|^p = 1 (p = 2: a circle; p > 2: a rounded square)."""
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    c, s = np.cos(t), np.sin(t)
    return np.stack([np.sign(c) * np.abs(c) ** (2 / p), np.sign(s) * np.abs(s) ** (2 / p)], axis=1)


def sweep(rings: list[tuple[float, float, float, float]], n: int = 96) -> trimesh.Trimesh:
    """A closed surface of revolution-like rings (a, b, p, z): superellipse half-axes a, b (m), exponent p,
    height z (m), in order along the profile; a ring with a <= 0 is a pole (one vertex)."""
    vertices, rows = [], []
    for a, b, p, z in rings:
        start = sum(len(r) for r in rows)
        if a <= 0:
            vertices.append(np.array([[0.0, 0.0, z]]))
        else:
            vertices.append(np.column_stack([superellipse(n, p) * [a, b], np.full(n, z)]))
        rows.append(np.arange(start, start + len(vertices[-1])))
    k = np.arange(n)
    faces = []
    for r0, r1 in zip(rows, rows[1:], strict=False):
        if len(r0) == 1 and len(r1) == 1:
            continue
        if len(r0) == 1:
            faces.append(np.column_stack([np.full(n, r0[0]), r1[k], r1[(k + 1) % n]]))
        elif len(r1) == 1:
            faces.append(np.column_stack([r0[k], np.full(n, r1[0]), r0[(k + 1) % n]]))
        else:
            faces.append(np.column_stack([r0[k], r1[k], r1[(k + 1) % n]]))
            faces.append(np.column_stack([r0[k], r1[(k + 1) % n], r0[(k + 1) % n]]))
    mesh = trimesh.Trimesh(np.vstack(vertices), np.vstack(faces), process=True)
    trimesh.repair.fix_normals(mesh)
    return mesh


def handle_centreline(R: float, t: float, zc: float, hx: float, hz: float, n: int = 200) -> np.ndarray:
    """(n + 14, 3) centreline of a mug handle on +x, in the xz-plane: a stub from inside the wall (radius R,
    thickness t) to R + 3 mm at z = zc - hz, a half-ellipse (hx out, hz up and down about zc), a stub back."""
    x0 = R + 0.003
    phi = np.linspace(-np.pi / 2, np.pi / 2, n)
    arc = np.stack([x0 + hx * np.cos(phi), np.zeros(n), zc + hz * np.sin(phi)], axis=1)
    stub = np.linspace(R - t / 2, x0, 8)[:-1]
    low = np.column_stack([stub, np.zeros(len(stub)), np.full(len(stub), zc - hz)])
    high = low[::-1].copy()
    high[:, 2] = zc + hz
    return np.concatenate([low, arc, high])


def tube(line: np.ndarray, ry: float, rr: float, n: int = 24) -> trimesh.Trimesh:
    """A closed tube along a polyline (L, 3) in the xz-plane with an elliptic section: ry across (along y),
    rr in the plane (m); its ends capped."""
    tangent = np.gradient(line, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    y = np.array([0.0, 1.0, 0.0])
    normal = np.cross(tangent, y)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    V = (line[:, None] + rr * np.cos(t)[None, :, None] * normal[:, None]
         + ry * np.sin(t)[None, :, None] * y).reshape(-1, 3)
    L, k = len(line), np.arange(n)
    i = np.arange(L - 1)[:, None]
    a, b = i * n + k, i * n + (k + 1) % n
    c, d = a + n, b + n
    side = np.concatenate([np.stack([a, c, d], -1).reshape(-1, 3), np.stack([a, d, b], -1).reshape(-1, 3)])
    c0, c1 = len(V), len(V) + 1
    caps = np.concatenate([np.column_stack([np.full(n, c0), (k + 1) % n, k]),
                           np.column_stack([np.full(n, c1), (L - 1) * n + k, (L - 1) * n + (k + 1) % n])])
    mesh = trimesh.Trimesh(np.vstack([V, line[0], line[-1]]), np.concatenate([side, caps]), process=True)
    trimesh.repair.fix_normals(mesh)
    return mesh


def polyline_distance(points: np.ndarray, line: np.ndarray, step: float = 0.0003) -> np.ndarray:
    """(Q,) distance (m) of points (Q, 3) to a polyline (L, 3), sampled every ``step`` metres."""
    dense = []
    for a, b in zip(line[:-1], line[1:], strict=False):
        n = max(2, int(np.linalg.norm(b - a) / step))
        dense.append(a + np.linspace(0, 1, n, endpoint=False)[:, None] * (b - a))
    return cKDTree(np.concatenate([*dense, line[-1:]])).query(points)[0]


def sdf_mesh(sdf, lo: np.ndarray, hi: np.ndarray, h: float = 0.0012) -> trimesh.Trimesh:
    """The zero level set of a signed distance sdf((Q, 3)) -> (Q,) (negative inside) on a grid of spacing h
    over the box lo..hi (m): marching cubes, so a handle and a body join smoothly into one closed surface."""
    from skimage.measure import marching_cubes

    axes = [np.arange(lo[i], hi[i] + h, h) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    volume = sdf(grid.reshape(-1, 3)).reshape(grid.shape[:3])
    v, f, _, _ = marching_cubes(volume, 0.0, spacing=(h, h, h))
    mesh = trimesh.Trimesh(v + np.asarray(lo), f, process=True)
    trimesh.repair.fix_normals(mesh)
    return mesh


def subdivide(mesh: trimesh.Trimesh, max_edge: float = MAX_EDGE) -> trimesh.Trimesh:
    """The mesh with every edge at most max_edge metres (the part masks are per vertex)."""
    v, f = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=max_edge)
    return trimesh.Trimesh(v, f, process=True)


def _azimuth_deg(V: np.ndarray) -> np.ndarray:
    """(V,) absolute azimuth of each vertex from +x (the handle side), degrees in [0, 180]."""
    return np.degrees(np.abs(np.arctan2(V[:, 1], V[:, 0])))


# ----------------------------------------------------------------------------------------------------------
# the classes
# ----------------------------------------------------------------------------------------------------------

def bottle(rng: np.random.Generator, name: str = "bottle") -> Instance:
    """A bottle: height 0.15-0.30, body width 0.05-0.09 (round, or with probability 0.4 a rounded square of
    exponent 3.5-6; with probability 0.6 flattened to depth 0.6-1.0 of the width), a shoulder over 12-25 % of
    the height to a neck of radius 0.010-0.017 and 0.01-0.04 long, a cap 0.015-0.03 high, 1-4 mm wider.
    Parts: pour = 35-65 % of the height, open = the cap, handover = 5-30 % of the height."""
    H, W = rng.uniform(0.15, 0.30), rng.uniform(0.05, 0.09)
    square = rng.uniform() < 0.4
    p = rng.uniform(3.5, 6.0) if square else 2.0
    aspect = rng.uniform(0.6, 1.0) if rng.uniform() < 0.6 else 1.0
    a, b = W / 2, W / 2 * aspect
    cap_h = rng.uniform(0.015, 0.03)
    r_neck = rng.uniform(0.010, 0.017)
    r_cap = r_neck + rng.uniform(0.001, 0.004)
    z_neck = H - cap_h - rng.uniform(0.01, 0.04)
    z_shoulder = z_neck - rng.uniform(0.12, 0.25) * H
    rings = [(0, 0, 2, 0.0), (a - 0.004, b - 0.004, p, 0.0), (a, b, p, 0.004)]
    rings += [(a, b, p, z) for z in np.linspace(0.01, z_shoulder, 6)]
    for s in np.linspace(0, 1, 10)[1:]:  # a cosine shoulder, squircle to circle
        w = 0.5 - 0.5 * np.cos(np.pi * s)
        rings.append((a + (r_neck - a) * w, b + (r_neck - b) * w, p + (2 - p) * w,
                      z_shoulder + s * (z_neck - z_shoulder)))
    rings += [(r_neck, r_neck, 2, H - cap_h - 0.0005), (r_cap, r_cap, 2, H - cap_h),
              (r_cap, r_cap, 2, H - 0.002), (r_cap - 0.002, r_cap - 0.002, 2, H), (0, 0, 2, H)]
    mesh = subdivide(sweep(rings))
    z = mesh.vertices[:, 2]
    zn = z / H
    regions = {"pour": (zn >= 0.35) & (zn <= 0.65), "open": z >= H - cap_h - 0.001,
               "handover": (zn >= 0.05) & (zn <= 0.30)}
    return Instance(name, "bottle", mesh, regions,
                    {"height": H, "width": W, "depth": 2 * b, "exponent": p, "cap_height": cap_h,
                     "neck_radius": r_neck, "shoulder": z_shoulder / H})


def mug(rng: np.random.Generator, name: str = "mug", separate_handle: bool = False) -> Instance:
    """A mug: diameter 0.07-0.09, height 0.08-0.11, wall 3-5 mm, floor 5-8 mm, a handle on +x reaching
    0.018-0.030 out from R + 3 mm over +-0.022-0.036 (at most 36 % of the height) about 45-55 % of the
    height, section 4-7 mm across by 3-5 mm. The handle is joined to the body (one surface, by marching
    cubes) or, with ``separate_handle``, a separate closed shell pushed into the wall, as some scanned models
    are.
    Parts: drink = the handle outside the wall; handover = body 30-80 % of the height, at least 120 degrees
    from the handle; stack = body above 88 %; store = body 8-45 %, at least 90 degrees from the handle. The
    body's parts take both sides of the wall, as the dataset's do."""
    W, H = rng.uniform(0.07, 0.09), rng.uniform(0.08, 0.11)
    R = W / 2
    t, zb = rng.uniform(0.003, 0.005), rng.uniform(0.005, 0.008)
    hz = rng.uniform(0.022, min(0.036, 0.36 * H))
    zc, hx = rng.uniform(0.45, 0.55) * H, rng.uniform(0.018, 0.03)
    ry, rr = rng.uniform(0.004, 0.007), rng.uniform(0.003, 0.005)
    line = handle_centreline(R, t, zc, hx, hz)
    if separate_handle:
        body = subdivide(sweep([(0, 0, 2, 0), (R, R, 2, 0), (R, R, 2, H), (R - t, R - t, 2, H),
                                (R - t, R - t, 2, zb), (0, 0, 2, zb)]))
        handle = subdivide(tube(line, ry, rr))
        mesh = trimesh.util.concatenate([body, handle])
        of_handle = np.r_[np.zeros(len(body.vertices), bool), np.ones(len(handle.vertices), bool)]
    else:
        def sdf(Q: np.ndarray) -> np.ndarray:
            r = np.hypot(Q[:, 0], Q[:, 1])
            outside = np.maximum.reduce([r - R, -Q[:, 2], Q[:, 2] - H])
            cavity = np.maximum(r - (R - t), zb - Q[:, 2])
            return np.maximum(np.minimum(outside, polyline_distance(Q, line) - 0.5 * (ry + rr)), -cavity)

        lo = np.array([-R - 0.004, -R - 0.004, -0.004])
        mesh = subdivide(sdf_mesh(sdf, lo, np.array([R + hx + 0.012, R + 0.004, H + 0.004])))
        mesh.vertices[:, 2] -= mesh.vertices[:, 2].min()
        of_handle = np.ones(len(mesh.vertices), bool)
    V = mesh.vertices
    outside_wall = np.hypot(V[:, 0], V[:, 1]) > R + 0.001
    handle_part = of_handle & outside_wall
    # a separate handle's stubs inside the wall are in no part
    body = ~of_handle if separate_handle else ~outside_wall
    zn, az = V[:, 2] / H, _azimuth_deg(V)
    # the body's parts take both sides of the wall, as the dataset's do (a pinch over the rim holds a mug)
    regions = {"drink": handle_part, "handover": body & (zn >= 0.3) & (zn <= 0.8) & (az >= 120),
               "stack": body & (zn >= 0.88), "store": body & (zn >= 0.08) & (zn <= 0.45) & (az >= 90)}
    return Instance(name, "mug", mesh, regions,
                    {"height": H, "width": W, "wall": t, "handle_reach": hx + 0.003 + rr,
                     "handle_half_height": hz, "separate_handle": separate_handle})


def cup(rng: np.random.Generator, name: str = "cup") -> Instance:
    """A tapered cup: height 0.06-0.11, top radius 0.030-0.045, bottom radius 1.1-1.45 times smaller, wall
    2-3 mm, floor 4 mm, with probability 0.5 a 2 mm lip at the rim. Parts: stack = above 80 % of the height,
    handover = 20-60 % (both sides of the wall)."""
    H, r_top = rng.uniform(0.06, 0.11), rng.uniform(0.03, 0.045)
    r_bottom = r_top / rng.uniform(1.1, 1.45)
    t, zb = rng.uniform(0.002, 0.003), 0.004
    lip = bool(rng.uniform() < 0.5)

    def r(z: float) -> float:
        return r_bottom + (r_top - r_bottom) * z / H

    rings = [(0, 0, 2, 0), (r(0), r(0), 2, 0)]
    rings += [(r(z), r(z), 2, z) for z in np.linspace(0.005, H - 0.004, 6)]
    if lip:
        rings += [(r(H) + 0.002, r(H) + 0.002, 2, H - 0.003), (r(H) + 0.002, r(H) + 0.002, 2, H)]
    else:
        rings += [(r(H), r(H), 2, H)]
    rings += [(r(z) - t, r(z) - t, 2, z) for z in np.linspace(H, zb, 6)] + [(0, 0, 2, zb)]
    mesh = subdivide(sweep(rings))
    zn = mesh.vertices[:, 2] / H  # both sides of the wall, as the dataset's parts
    return Instance(name, "cup", mesh, {"stack": zn >= 0.8, "handover": (zn >= 0.2) & (zn <= 0.6)},
                    {"height": H, "top_width": 2 * r_top, "bottom_width": 2 * r_bottom, "lip": lip})


def fruit(rng: np.random.Generator, name: str = "fruit") -> Instance:
    """A round fruit: an ellipsoid of half-axes a = 0.025-0.045, b = 0.85-1 a, c = 0.8-1.15 a with
    low-frequency bumps (3 % about the equator, 2 % flattening at the poles), apple- or orange-like. Parts:
    handover = above 60 % of the height (the top half), stack = 30-60 % (the equator band)."""
    a = rng.uniform(0.025, 0.045)
    b, c = a * rng.uniform(0.85, 1.0), a * rng.uniform(0.8, 1.15)
    sphere = trimesh.creation.icosphere(subdivisions=5)
    V = sphere.vertices.copy()
    azimuth, polar = np.arctan2(V[:, 1], V[:, 0]), np.arccos(np.clip(V[:, 2], -1, 1))
    bump = 1 + 0.03 * np.sin(3 * azimuth + rng.uniform(0, 6)) * np.sin(polar) + 0.02 * np.cos(2 * polar)
    V = V * bump[:, None] * [a, b, c]
    V[:, 2] -= V[:, 2].min()
    mesh = subdivide(trimesh.Trimesh(V, sphere.faces, process=True))
    zn = mesh.vertices[:, 2] / mesh.vertices[:, 2].max()
    return Instance(name, "fruit", mesh, {"handover": zn >= 0.6, "stack": (zn >= 0.3) & (zn <= 0.6)},
                    {"height": float(mesh.vertices[:, 2].max()), "width": 2 * a, "depth": 2 * b})


def build(counts: dict[str, int], seed: int) -> list[Instance]:
    """counts[class] instances of each class, named ``bottle00``...; instance i of a class is drawn from its
    own Generator (seed, class index, i), so it is the same whatever the other counts. Every second mug has
    a separate handle shell."""
    out = []
    for c, category in enumerate(CLASSES):
        for i in range(counts.get(category, 0)):
            rng, name = np.random.default_rng([seed, c, i]), f"{category}{i:02d}"
            if category == "mug":
                out.append(mug(rng, name, separate_handle=i % 2 == 1))
            else:
                out.append({"bottle": bottle, "cup": cup, "fruit": fruit}[category](rng, name))
    return out
