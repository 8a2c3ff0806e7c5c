"""Benchmark scenes (issue 5), each defined once as numpy geometry (no bpy here).

A ``BenchScene`` is a list of quad-mesh objects (vertices welded inside an
object, one reflectance and one emitted radiance per object), optional
Blender-style lights (solver light dataclasses), a uniform world radiance and
one camera.  ``to_solver`` turns it into a solver ``Scene`` with one bake point
per face corner (at its vertex, with the face's normal: what Cycles' vertex
bake evaluates); ``tests/benchmarks/bench_cycles.py`` builds the same scene in
bpy.  Per-vertex tables (``vertex_table``) are concatenated over objects in
order: the row order of every bake and reference.

Scenes (``SCENES``):

* ``cornell``     Cornell's published box (tests/scenes/cornell.py, 8 x 8 cuts), COMBINED.
* ``furnace``     closed 1 m box, every face emits L_e = 1 and reflects rho = 0.9:
                  analytic COMBINED L = L_e / (1 - rho) = 10 everywhere.
* ``squares_parallel``, ``squares_perpendicular``  a unit-square emitter over / beside a unit-square
                  receiver (8 x 8 cuts): analytic LIGHTING (irradiance / pi) = L_e F(point -> emitter)
                  by Lambert's contour formula (the emitter reflects nothing, so there is no
                  interreflection).
* ``courtyard``   an open 8 x 8 m courtyard (3 m walls, a block in the middle), sun + uniform sky.
* ``two_rooms``   two 4 x 3 x 2.5 m rooms joined by a door, one ceiling light each; the camera
                  stands in room A and sees room B only through the door.
* ``white_room``  a 3 x 3 x 2.5 m room, rho = 0.97 everywhere, one small bright ceiling emitter.
"""
from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass, field

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)


# --------------------------------------------------------------------------- data


@dataclass
class BenchObject:
    name: str
    vertices: np.ndarray  # (V, 3) metres
    faces: np.ndarray  # (F, 4) quads, CCW seen from the baked side
    reflectance: np.ndarray  # (3,)
    emission: np.ndarray  # (3,) radiance, both sides


@dataclass
class BenchScene:
    name: str
    title: str
    objects: list
    camera: dict  # position, rotation (world-from-camera), lens, sensor_width, sensor_height, sensor_fit,
    #               resolution, clip_start
    lights: list = field(default_factory=list)  # solver SunLight / PointLight / ... (Blender parameters)
    environment: np.ndarray = field(default_factory=lambda: np.zeros(3))
    quantity: str = "combined"  # which bake is compared: combined (Cycles COMBINED) or lighting (DIFFUSE)
    analytic: object = None  # callable(scene) -> (N, 3) per-vertex exact value, or None
    excluded: tuple = ()  # object names left out of the error (emitters: constant emission)
    score: object = None  # optional callable(positions (N,3)) -> (N,) bool: further rows that enter the error
    bounces: int = 64  # Cycles bounces (long paths need more: rho^bounces must be negligible)
    notes: str = ""


def vertex_table(bs: BenchScene):
    """Per-vertex rows over all objects: positions (N,3), normals (N,3) (mean of the face normals
    of its corners), object index (N,), and the mask of rows that enter the error."""
    pos, nrm, obj = [], [], []
    for k, o in enumerate(bs.objects):
        v = np.asarray(o.vertices, float)
        f = np.asarray(o.faces)
        q = v[f]
        fn = np.cross(q[:, 2] - q[:, 0], q[:, 3] - q[:, 1])
        fn /= np.linalg.norm(fn, axis=1, keepdims=True)
        n = np.zeros_like(v)
        np.add.at(n, f.ravel(), np.repeat(fn, 4, axis=0))
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
        pos.append(v)
        nrm.append(n)
        obj.append(np.full(len(v), k))
    obj = np.concatenate(obj)
    names = [o.name for o in bs.objects]
    keep = np.array([names[i] not in bs.excluded for i in obj])
    pos = np.concatenate(pos)
    if bs.score is not None:
        keep &= np.asarray(bs.score(pos), bool)
    return pos, np.concatenate(nrm), obj, keep


def to_solver(bs: BenchScene):
    """(Scene, BakePoints, corner_vertex (C,), n_vertices): every face corner at its vertex with
    the normal of the fan triangle holding it (Cycles' vertex bake); average corners with
    ``average_to_vertices`` to get the POINT-domain value Cycles writes."""
    from solver import BakePoints, Camera, Scene

    verts, faces, rho, emit = [], [], [], []
    off = 0
    for o in bs.objects:
        verts.append(np.asarray(o.vertices, float))
        faces.append(np.asarray(o.faces, np.int64) + off)
        rho += [np.asarray(o.reflectance, float)] * len(o.faces)
        emit += [np.asarray(o.emission, float)] * len(o.faces)
        off += len(o.vertices)
    v = np.concatenate(verts)
    f = np.concatenate(faces)
    c = bs.camera
    cam = Camera(position=np.asarray(c["position"], float), rotation=np.asarray(c["rotation"], float),
                 resolution=tuple(c["resolution"]), lens=c["lens"], sensor_width=c["sensor_width"],
                 sensor_height=c["sensor_height"], sensor_fit=c["sensor_fit"], clip_start=c["clip_start"])
    scene = Scene.from_polygons(v, np.arange(len(f)) * 4, np.full(len(f), 4), f.ravel(), np.array(rho),
                                np.array(emit), lights=list(bs.lights),
                                environment=np.asarray(bs.environment, float), detectors=[cam])
    corner_vertex = f.ravel()
    corner_poly = np.repeat(np.arange(len(f)), 4)
    corner_slot = np.tile(np.arange(4), len(f))
    tri = 2 * corner_poly + np.clip(corner_slot - 1, 0, 1)  # fan: corners 0,1,2 -> tri 0; 3 -> tri 1
    t = scene.vertices[scene.triangles[tri]]
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return scene, BakePoints(v[corner_vertex], n, tri), corner_vertex, len(v)


def average_to_vertices(values, corner_vertex, n_vertices):
    """POINT domain as Cycles writes it: the mean of each vertex's corners."""
    out = np.zeros((n_vertices, values.shape[1]))
    np.add.at(out, corner_vertex, values)
    return out / np.bincount(corner_vertex, minlength=n_vertices)[:, None]


def triangle_count(bs: BenchScene) -> int:
    return int(sum(2 * len(o.faces) for o in bs.objects))


# --------------------------------------------------------------------------- camera visibility


def camera_half_extents(c):
    """tan of the half field of view (x, y) of a Blender perspective camera (shift 0)."""
    rx, ry = c["resolution"]
    fit = c["sensor_fit"]
    if fit == "AUTO":
        fit = "HORIZONTAL" if rx >= ry else "VERTICAL"
    if fit == "HORIZONTAL":
        tx = 0.5 * c["sensor_width"] / c["lens"]
        ty = tx * ry / rx
    else:
        ty = 0.5 * (c["sensor_height"] if c["sensor_fit"] == "VERTICAL" else c["sensor_width"]) / c["lens"]
        tx = ty * rx / ry
    return tx, ty


def visible_vertices(bs: BenchScene):
    """(N,) bool: the vertex lies inside the camera frustum, the baked side faces the camera and the
    segment from the camera to it is unoccluded (embree).  This is the "in-view" set."""
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    pos, nrm, _, _ = vertex_table(bs)
    c = bs.camera
    cp = np.asarray(c["position"], float)
    R = np.asarray(c["rotation"], float)
    local = (pos - cp) @ R  # camera coordinates: looks along -Z
    depth = -local[:, 2]
    tx, ty = camera_half_extents(c)
    with np.errstate(divide="ignore", invalid="ignore"):
        inside = (depth > c["clip_start"]) & (np.abs(local[:, 0] / depth) <= tx) & (np.abs(local[:, 1] / depth) <= ty)
    facing = np.einsum("ij,ij->i", nrm, cp - pos) > 0
    tris = []
    for o in bs.objects:
        q = np.asarray(o.vertices, float)[np.asarray(o.faces)]
        tris.append(q[:, [0, 1, 2]])
        tris.append(q[:, [0, 2, 3]])
    tris = np.concatenate(tris).astype(np.float32)
    es = rtcore_scene.EmbreeScene()
    TriangleMesh(es, tris)
    d = pos - cp
    dist = np.linalg.norm(d, axis=1)
    diag = float(np.linalg.norm(np.ptp(pos, axis=0)))
    dirs = d / np.maximum(dist[:, None], 1e-300)
    hit = es.run(cp[None].repeat(len(pos), 0).astype(np.float32), dirs.astype(np.float32),
                 dists=np.maximum(dist - 1e-4 * diag, 0).astype(np.float32), query="OCCLUDED")
    return inside & facing & (np.asarray(hit) == -1)


# --------------------------------------------------------------------------- geometry helpers


def look_at(position, target, up=(0.0, 0.0, 1.0)):
    """World-from-camera rotation (columns: right, up, back) for a camera looking at target."""
    f = np.asarray(target, float) - np.asarray(position, float)
    f /= np.linalg.norm(f)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    return np.stack([r, u, -f], axis=1)


def make_camera(position, target, lens=24.0, resolution=(128, 128)):
    return {"position": np.asarray(position, float), "rotation": look_at(position, target), "lens": float(lens),
            "sensor_width": 36.0, "sensor_height": 24.0, "sensor_fit": "AUTO", "resolution": tuple(resolution),
            "clip_start": 1e-3}


def rect(origin, u, v, nu, nv):
    """Welded grid of nu x nv quads over origin + s u + t v; normal u x v."""
    o, u, v = (np.asarray(a, float) for a in (origin, u, v))
    s = np.linspace(0, 1, nu + 1)
    t = np.linspace(0, 1, nv + 1)
    S, T = np.meshgrid(s, t, indexing="ij")
    verts = o + S.reshape(-1, 1) * u + T.reshape(-1, 1) * v
    idx = np.arange((nu + 1) * (nv + 1)).reshape(nu + 1, nv + 1)
    faces = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], -1).reshape(-1, 4)
    return verts, faces


def rect_cells(origin, u, v, cell):
    nu = max(1, int(math.ceil(np.linalg.norm(u) / cell - 1e-9)))
    nv = max(1, int(math.ceil(np.linalg.norm(v) / cell - 1e-9)))
    return rect(origin, u, v, nu, nv)


def merge(parts):
    verts, faces, off = [], [], 0
    for v, f in parts:
        verts.append(v)
        faces.append(f + off)
        off += len(v)
    return np.concatenate(verts), np.concatenate(faces)


def obj(name, parts, rho, emit=(0.0, 0.0, 0.0)):
    v, f = merge(parts) if isinstance(parts, list) else parts
    return BenchObject(name, v, f, np.asarray(rho, float), np.asarray(emit, float))


def box_faces(lo, hi, cell, inward=True, skip=()):
    """The six faces of an axis-aligned box as separate grids (normals inward or outward);
    skip: any of '-x', '+x', '-y', '+y', '-z', '+z'."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    X, Y, Z = np.diag(hi - lo)
    # (key, origin, u, v) with u x v pointing OUT of the box
    faces = [("-z", lo, Y, X), ("+z", lo + Z, X, Y), ("-y", lo, X, Z), ("+y", lo + Y, Z, X),
             ("-x", lo, Z, Y), ("+x", lo + X, Y, Z)]
    out = []
    for key, o, u, v in faces:
        if key in skip:
            continue
        out.append(rect_cells(o, v, u, cell) if inward else rect_cells(o, u, v, cell))
    return out


def point_polygon_ff(points, normals, poly):
    """Unoccluded form factor from differential areas (points, normals) to a planar convex polygon
    (K,3), fully above each point's horizon: Lambert's contour formula
    F = 1/(2 pi) |sum_k gamma_k n . (r_k x r_k+1) / |r_k x r_k+1||.
    An edge through the point (collinear r_k, r_k+1) contributes nothing."""
    P = np.asarray(points, float)
    N = np.asarray(normals, float)
    V = np.asarray(poly, float)
    tot = np.zeros(len(P))
    for k in range(len(V)):
        a = V[k] - P
        b = V[(k + 1) % len(V)] - P
        cr = np.cross(a, b)
        ncr = np.linalg.norm(cr, axis=1)
        la, lb = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1)
        ok = (ncr > 1e-12 * np.maximum(la * lb, 1e-300)) & (la > 1e-12) & (lb > 1e-12)
        gamma = np.arctan2(ncr, np.einsum("ij,ij->i", a, b))
        tot += np.where(ok, gamma * np.einsum("ij,ij->i", N, cr) / np.where(ok, ncr, 1.0), 0.0)
    return np.abs(tot) / (2 * np.pi)


# --------------------------------------------------------------------------- scenes


def cornell() -> BenchScene:
    from tests.scenes import cornell as cb

    box = cb.cornell_box()
    objs = [BenchObject(n, box[n]["vertices"], box[n]["faces"], box[n]["reflectance"], box[n]["emission"])
            for n in cb.OBJECT_NAMES]
    cam = dict(box["camera"])
    cam = {k: cam[k] for k in ("position", "rotation", "lens", "sensor_width", "sensor_height", "sensor_fit",
                               "resolution", "clip_start")}
    return BenchScene("cornell", "Cornell box (published geometry, 8x8 cuts)", objs, cam, excluded=("light",),
                      notes="reference: tests/data/benchmarks/cornell.npz (Cycles 2 x 32768 spp, seeds 11 + 12)")


FURNACE_RHO = 0.9
FURNACE_LE = 1.0


def furnace() -> BenchScene:
    parts = box_faces((0, 0, 0), (1, 1, 1), 0.25)
    o = obj("box", parts, (FURNACE_RHO,) * 3, (FURNACE_LE,) * 3)

    def exact(bs):
        pos, _, _, _ = vertex_table(bs)
        return np.full((len(pos), 3), FURNACE_LE / (1 - FURNACE_RHO))

    return BenchScene("furnace", f"Furnace: closed box, L_e = {FURNACE_LE}, rho = {FURNACE_RHO}", [o],
                      make_camera((0.15, 0.15, 0.5), (0.9, 0.85, 0.45), lens=16.0), analytic=exact, bounces=1024,
                      notes="analytic COMBINED L = L_e / (1 - rho) = 10")


SQUARE_LE = 10.0
SQUARE_RHO = 0.8


def _squares(name, title, emitter_quad, cam, score=None):
    recv = obj("receiver", rect((0, 0, 0), (1, 0, 0), (0, 1, 0), 8, 8), (SQUARE_RHO,) * 3)
    q = np.asarray(emitter_quad, float)
    em = obj("emitter", (q, np.array([[0, 1, 2, 3]])), (0.0, 0.0, 0.0), (SQUARE_LE,) * 3)

    def exact(bs):
        pos, nrm, ob, _ = vertex_table(bs)
        out = np.zeros((len(pos), 3))
        r = ob == 0
        # vertices on the shared edge: the value is the limit from inside the receiver (the contour
        # formula is singular on the emitter's edge), so evaluate 1e-9 m towards the receiver's centre
        p = pos[r] + 1e-9 * (np.array([0.5, 0.5, 0.0]) - pos[r])
        out[r] = SQUARE_LE * point_polygon_ff(p, nrm[r], q)[:, None]
        return out

    return BenchScene(name, title, [recv, em], cam, quantity="lighting", analytic=exact, excluded=("emitter",),
                      score=score, notes="analytic LIGHTING = L_e * F(vertex -> emitter), Lambert's contour formula")


def squares_parallel() -> BenchScene:
    # emitter at z = 1 facing down (both sides emit anyway)
    quad = [(0, 0, 1), (0, 1, 1), (1, 1, 1), (1, 0, 1)]
    return _squares("squares_parallel", "Parallel unit squares, gap 1 (analytic)", quad,
                    make_camera((0.5, -1.2, 0.6), (0.5, 0.5, 0.0), lens=20.0))


def squares_perpendicular() -> BenchScene:
    # emitter in the plane y = 1 (shares the receiver's edge y = 1), facing -y
    quad = [(1, 1, 0), (1, 1, 1), (0, 1, 1), (0, 1, 0)]
    # The two receiver corners on the shared edge are left out: there the exact value depends on the
    # direction the corner is approached from (0.25 .. 0.5 of L_e), so no bake value is "right".
    def score(pos):
        return ~((np.abs(pos[:, 1] - 1) < 1e-9) & ((np.abs(pos[:, 0]) < 1e-9) | (np.abs(pos[:, 0] - 1) < 1e-9)))

    return _squares("squares_perpendicular", "Perpendicular unit squares sharing an edge (analytic)", quad,
                    make_camera((0.5, -1.0, 1.0), (0.5, 0.5, 0.0), lens=20.0), score=score)


def courtyard() -> BenchScene:
    from solver import SunLight

    L, H, cell = 8.0, 3.0, 0.5
    ground = obj("ground", rect_cells((0, 0, 0), (L, 0, 0), (0, L, 0), cell), (0.45, 0.42, 0.38))
    walls = obj("walls", box_faces((0, 0, 0), (L, L, H), cell, inward=True, skip=("-z", "+z")), (0.7, 0.68, 0.62))
    # the block's footprint is off the ground's vertex grid: a vertex exactly on a contact line has
    # corners on both sides of it, which Cycles evaluates differently (see docs/benchmarks.md)
    block = obj("block", box_faces((3.2, 3.6, 0), (4.9, 4.4, 1.5), cell, inward=False, skip=("-z",)),
                (0.6, 0.3, 0.25))
    d = np.array([-0.5, 0.35, -0.75])
    sun = SunLight(direction=d / np.linalg.norm(d), strength=np.array([3.0, 2.85, 2.6]), angle=math.radians(1.0))

    def off_rim_corners(pos):
        # the walls' four top corners: there one wall's top edge starts its sun shadow on the
        # other, so the value depends on the direction of approach (lit along the face's
        # diagonal, dark along the rim). Cycles itself bakes the two sunlit ones differently:
        # lit at (0, 0, H), dark at (L, L, H), which was 96 % of the in-view error
        corner = np.isclose(pos[:, 2], H) & np.isin(pos[:, 0], (0.0, L)) & np.isin(pos[:, 1], (0.0, L))
        return ~corner

    return BenchScene("courtyard", "Open courtyard, sun + uniform sky", [ground, walls, block],
                      make_camera((0.6, 0.6, 4.5), (5.0, 5.5, 0.5), lens=18.0), lights=[sun],
                      environment=np.array([0.25, 0.32, 0.45]), score=off_rim_corners,
                      notes="sun 3 W/m^2, angle 1 deg; sky radiance (0.25, 0.32, 0.45); the walls' 4 top "
                            "corners left out (a shadow starts there: the limit depends on the direction)")


def two_rooms() -> BenchScene:
    W, D, H, cell = 4.0, 3.0, 2.5, 0.5
    t = 0.1  # dividing wall thickness
    y0, y1, zd = 1.15, 1.85, 2.0  # door: y in [y0, y1], z in [0, zd] (jambs off the floor's vertex grid)
    parts = box_faces((0, 0, 0), (2 * W, D, H), cell)
    xa, xb = W - t / 2, W + t / 2
    for x, sign in ((xa, -1), (xb, 1)):
        # the wall sheet facing each room, around the door
        for (ya, yb, za, zb) in ((0, y0, 0, H), (y1, D, 0, H), (y0, y1, zd, H)):
            o = (x, ya, za)
            u, v = (0, yb - ya, 0), (0, 0, zb - za)
            parts.append(rect_cells(o, u, v, cell) if sign > 0 else rect_cells(o, v, u, cell))
    # door jambs and lintel (faces inside the opening, normals into the opening)
    parts.append(rect_cells((xa, y0, 0), (0, 0, zd), (t, 0, 0), cell))  # at y = y0, normal +y
    parts.append(rect_cells((xa, y1, 0), (t, 0, 0), (0, 0, zd), cell))  # at y = y1, normal -y
    parts.append(rect_cells((xa, y0, zd), (0, y1 - y0, 0), (t, 0, 0), cell))  # lintel, normal -z
    room = obj("rooms", parts, (0.65, 0.62, 0.58))
    lights = []
    for k, cx in enumerate((W / 2, 1.5 * W)):
        q = np.array([(cx - 0.25, 1.25, H - 0.01), (cx + 0.25, 1.25, H - 0.01), (cx + 0.25, 1.75, H - 0.01),
                      (cx - 0.25, 1.75, H - 0.01)])
        lights.append(obj(f"light_{'ab'[k]}", (q[::-1].copy(), np.array([[0, 1, 2, 3]])), (0, 0, 0),
                          (30.0, 28.0, 24.0)))
    # camera in room A looking at the dividing wall and the door: room B shows only through the door
    cam = make_camera((0.4, 0.4, 1.5), (W, 1.8, 1.0), lens=20.0)
    return BenchScene("two_rooms", "Two rooms joined by a door, camera in room A", [room] + lights, cam,
                      excluded=("light_a", "light_b"), notes="importance showcase: in-view error is room A + door view")


def white_room() -> BenchScene:
    W, D, H, cell = 3.0, 3.0, 2.5, 0.5
    room = obj("room", box_faces((0, 0, 0), (W, D, H), cell), (0.97, 0.97, 0.97))
    s = 0.2
    q = np.array([(1.5 - s / 2, 1.5 - s / 2, H - 0.01), (1.5 + s / 2, 1.5 - s / 2, H - 0.01),
                  (1.5 + s / 2, 1.5 + s / 2, H - 0.01), (1.5 - s / 2, 1.5 + s / 2, H - 0.01)])
    light = obj("light", (q[::-1].copy(), np.array([[0, 1, 2, 3]])), (0, 0, 0), (100.0, 100.0, 100.0))
    return BenchScene("white_room", "Stiff white room, rho = 0.97, small bright emitter", [room, light],
                      make_camera((0.3, 0.3, 1.6), (2.5, 2.6, 0.9), lens=16.0), excluded=("light",), bounces=1024,
                      notes="0.2 x 0.2 m emitter, radiance 100, 1 cm under the ceiling")


def furnished() -> BenchScene:
    """Issue 7's interior at a size Cycles can still make a reference for: two rooms of
    bench_scale.py (4 x 3 x 2.5 m, a doorway in a 10 cm wall, a lamp 5 cm under each ceiling)
    with three boxes standing on each floor; the camera in room A looks through the door."""
    W, D, H, cell, t = 4.0, 3.0, 2.5, 0.25, 0.1
    y0, y1, zd = 1.1, 2.0, 2.0
    parts = box_faces((0, 0, 0), (2 * W, D, H), cell)
    xa, xb = W - t / 2, W + t / 2
    for x, sign in ((xa, -1), (xb, 1)):
        for (ya, yb, za, zb) in ((0, y0, 0, H), (y1, D, 0, H), (y0, y1, zd, H)):
            u, v = (0, yb - ya, 0), (0, 0, zb - za)
            parts.append(rect_cells((x, ya, za), u, v, cell) if sign > 0 else rect_cells((x, ya, za), v, u, cell))
    parts.append(rect_cells((xa, y0, 0), (0, 0, zd), (t, 0, 0), cell))
    parts.append(rect_cells((xa, y1, 0), (t, 0, 0), (0, 0, zd), cell))
    parts.append(rect_cells((xa, y0, zd), (0, y1 - y0, 0), (t, 0, 0), cell))
    objects = [obj("rooms", parts, (0.7, 0.66, 0.6))]
    boxes = []
    for x0 in (0.0, W + t / 2):
        for (bx, by, sx, sy, sz) in ((0.6, 0.4, 0.8, 0.5, 0.8), (2.4, 1.9, 0.9, 0.7, 0.5), (1.4, 2.1, 0.5, 0.5, 1.2)):
            boxes += box_faces((x0 + bx, by, 0), (x0 + bx + sx, by + sy, sz), 0.1, inward=False, skip=("-z",))
    objects.append(obj("boxes", boxes, (0.5, 0.4, 0.3)))
    for k, x0 in enumerate((0.0, W + t / 2)):
        q = np.array([(x0 + 1.6, 1.2, H - 0.05), (x0 + 2.4, 1.2, H - 0.05), (x0 + 2.4, 1.8, H - 0.05),
                      (x0 + 1.6, 1.8, H - 0.05)])
        objects.append(obj(f"light_{'ab'[k]}", (q[::-1].copy(), np.array([[0, 1, 2, 3]])), (0, 0, 0),
                           (12.0, 12.0, 12.0)))
    cam = make_camera((0.4, 0.4, 1.6), (W + 1.5, 1.5, 1.0), lens=24.0, resolution=(128, 96))
    return BenchScene("furnished", "Two furnished rooms (issue 7's interior), camera in room A", objects, cam,
                      excluded=("light_a", "light_b"), notes="scale: boxes on the floors, lamps 5 cm under the ceilings")


# in the order of the run (the most telling first: a run stopped early keeps what is done)
SCENES = {f.__name__: f for f in (cornell, two_rooms, furnace, squares_parallel, squares_perpendicular, courtyard,
                                   white_room, furnished)}


if __name__ == "__main__":
    for name, make in SCENES.items():
        bs = make()
        pos, nrm, ob, keep = vertex_table(bs)
        vis = visible_vertices(bs)
        print(f"{name:22s} {triangle_count(bs):5d} triangles {len(pos):5d} vertices, {keep.sum():5d} scored, "
              f"{(vis & keep).sum():5d} in view")
