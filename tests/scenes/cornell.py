"""The Cornell box (pure numpy, no bpy), shared by tests, the demo and benchmarks.

Geometry: Cornell's published measurements ("Cornell Box Data",
https://www.graphics.cornell.edu/online/box/data.html), in millimetres with
+Y up and the camera looking along +Z.  Converted here to Blender conventions:
metres, Z up, right-handed, by the proper rotation

    (x, y, z)_blender = (-x, z, y)_cornell / 1000

so the box spans x in [-0.556, 0], y in [0, 0.5592], z in [0, 0.5488]; the
camera sits at y = -0.8 looking along +Y (image right = +X): the red wall
(x ~ -0.555) is on the left of the image, the green wall (x = 0) on the right,
as in Cornell's photograph.

Every wall and every block face is an 8 x 8 grid of quads (bilinear in the
published corners; the published walls are a few mm off rectangular/planar and
that is kept).  Vertices are welded inside each face grid; the faces of a block
are separate grids (their edge vertices are duplicated).  Face winding makes
every normal point into the room (walls) or out of the block (blocks); the
light quad's normal points down.

The light is one quad, the published light rectangle moved 1 mm below the
ceiling (y_cornell = 547.8 mm).  Its ``emission`` is radiance
(W m^-2 sr^-1), emitted from both sides as Cycles does for mesh emitters:
``LIGHT_COLOR * LIGHT_STRENGTH`` = (1, 0.85, 0.6) * 15.  It reflects nothing
(reflectance 0, black base colour in Blender).  Because it emits upwards too,
the ceiling right above it (1 mm gap) is very bright: the ceiling grid vertex
at (-0.278, 0.2796, 0.5488) sits over the light's centre and bakes to about
0.73 * L (hidden from the camera; a near-field test for the solver).

Reflectances (commonly used RGB approximations of Cornell's spectra):
white (0.73, 0.73, 0.73), red (0.63, 0.065, 0.05), green (0.14, 0.45, 0.091).

Camera (published): position (278, 273, -800) mm, direction +Z, up +Y, focal
length 35 mm, film 25 x 25 mm, i.e. a 39.31 deg field of view; in Blender
terms a camera at (-0.278, -0.8, 0.273) with rotation Euler X = 90 deg
(looking along +Y, +Z up), lens 35 mm, sensor 25 mm, sensor fit AUTO, 256 x 256.

``cornell_box()`` returns a dict: one entry per name in ``OBJECT_NAMES`` with
``vertices`` (V,3) float64 metres, ``faces`` (F,4) int64 quads, ``reflectance`` (3,),
``emission`` (3,), and ``"camera"``: a dict with ``position`` (3,), ``rotation``
(3,3) world-from-camera (camera looks along -Z, +Y up), ``lens``,
``sensor_width``, ``sensor_height`` (mm), ``sensor_fit``, ``resolution``,
``fov`` (radians), ``clip_start``.
"""
from __future__ import annotations

import math

import numpy as np

GRID = 8

WHITE = np.array([0.73, 0.73, 0.73])
RED = np.array([0.63, 0.065, 0.05])
GREEN = np.array([0.14, 0.45, 0.091])
BLACK = np.zeros(3)
LIGHT_COLOR = np.array([1.0, 0.85, 0.6])
LIGHT_STRENGTH = 15.0
LIGHT_OFFSET_MM = 1.0  # below the ceiling

OBJECT_NAMES = ("floor", "ceiling", "back", "left", "right", "short_block", "tall_block", "light")

# Published data, millimetres, Cornell frame (+Y up).
_FLOOR = [(552.8, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 559.2), (549.6, 0.0, 559.2)]
_CEILING = [(556.0, 548.8, 0.0), (556.0, 548.8, 559.2), (0.0, 548.8, 559.2), (0.0, 548.8, 0.0)]
_BACK = [(549.6, 0.0, 559.2), (0.0, 0.0, 559.2), (0.0, 548.8, 559.2), (556.0, 548.8, 559.2)]
_RIGHT = [(0.0, 0.0, 559.2), (0.0, 0.0, 0.0), (0.0, 548.8, 0.0), (0.0, 548.8, 559.2)]  # green
_LEFT = [(552.8, 0.0, 0.0), (549.6, 0.0, 559.2), (556.0, 548.8, 559.2), (556.0, 548.8, 0.0)]  # red
_LIGHT = [(343.0, 548.8, 227.0), (343.0, 548.8, 332.0), (213.0, 548.8, 332.0), (213.0, 548.8, 227.0)]
_SHORT = [
    [(130.0, 165.0, 65.0), (82.0, 165.0, 225.0), (240.0, 165.0, 272.0), (290.0, 165.0, 114.0)],
    [(290.0, 0.0, 114.0), (290.0, 165.0, 114.0), (240.0, 165.0, 272.0), (240.0, 0.0, 272.0)],
    [(130.0, 0.0, 65.0), (130.0, 165.0, 65.0), (290.0, 165.0, 114.0), (290.0, 0.0, 114.0)],
    [(82.0, 0.0, 225.0), (82.0, 165.0, 225.0), (130.0, 165.0, 65.0), (130.0, 0.0, 65.0)],
    [(240.0, 0.0, 272.0), (240.0, 165.0, 272.0), (82.0, 165.0, 225.0), (82.0, 0.0, 225.0)],
]
_TALL = [
    [(423.0, 330.0, 247.0), (265.0, 330.0, 296.0), (314.0, 330.0, 456.0), (472.0, 330.0, 406.0)],
    [(423.0, 0.0, 247.0), (423.0, 330.0, 247.0), (472.0, 330.0, 406.0), (472.0, 0.0, 406.0)],
    [(472.0, 0.0, 406.0), (472.0, 330.0, 406.0), (314.0, 330.0, 456.0), (314.0, 0.0, 456.0)],
    [(314.0, 0.0, 456.0), (314.0, 330.0, 456.0), (265.0, 330.0, 296.0), (265.0, 0.0, 296.0)],
    [(265.0, 0.0, 296.0), (265.0, 330.0, 296.0), (423.0, 330.0, 247.0), (423.0, 0.0, 247.0)],
]
_CAM_POS = (278.0, 273.0, -800.0)
_CAM_FOCAL_MM = 35.0
_CAM_FILM_MM = 25.0

# (x, y, z)_blender = M @ (x, y, z)_cornell / 1000 ; det(M) = +1
CORNELL_TO_BLENDER = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])


def to_blender(points_mm):
    return np.asarray(points_mm, float) @ CORNELL_TO_BLENDER.T / 1000.0


def _quad_normal(c):
    n = np.cross(c[2] - c[0], c[3] - c[1])
    return n / np.linalg.norm(n)


def grid_quad(corners, n=GRID, outward=None):
    """n x n welded grid of quads, bilinear in the 4 corners (in order).
    ``outward``: a vector the face normal must have a positive component along."""
    c = np.asarray(corners, float)
    if outward is not None and np.dot(_quad_normal(c), outward) < 0:
        c = c[::-1].copy()
    t = np.linspace(0.0, 1.0, n + 1)
    u, v = np.meshgrid(t, t, indexing="xy")  # u along c0->c1, v along c0->c3
    u, v = u.ravel()[:, None], v.ravel()[:, None]
    verts = (1 - u) * (1 - v) * c[0] + u * (1 - v) * c[1] + u * v * c[2] + (1 - u) * v * c[3]
    faces = []
    for j in range(n):
        for i in range(n):
            a = j * (n + 1) + i
            faces.append((a, a + 1, a + n + 2, a + n + 1))
    return verts, np.array(faces, dtype=np.int64)


def _merge(parts):
    verts, faces, off = [], [], 0
    for v, f in parts:
        verts.append(v)
        faces.append(f + off)
        off += len(v)
    return np.concatenate(verts), np.concatenate(faces)


def camera():
    pos = to_blender([_CAM_POS])[0]
    # world-from-camera: columns = camera x (right), y (up), z (backwards) in world
    right = np.array([1.0, 0.0, 0.0])
    up = np.array([0.0, 0.0, 1.0])
    back = np.array([0.0, -1.0, 0.0])
    rot = np.stack([right, up, back], axis=1)
    return {
        "position": pos,
        "rotation": rot,
        "lens": _CAM_FOCAL_MM,
        "sensor_width": _CAM_FILM_MM,
        "sensor_height": _CAM_FILM_MM,
        "sensor_fit": "AUTO",
        "resolution": (256, 256),
        "fov": 2.0 * math.atan(0.5 * _CAM_FILM_MM / _CAM_FOCAL_MM),
        "clip_start": 0.01,
    }


def cornell_box(grid=GRID):
    room_center = to_blender([(278.0, 274.4, 279.6)])[0]

    def wall(corners_mm):
        c = to_blender(corners_mm)
        return grid_quad(c, grid, outward=room_center - c.mean(axis=0))

    def block(faces_mm):
        allc = to_blender([p for f in faces_mm for p in f])
        centroid = allc.mean(axis=0)
        parts = []
        for f in faces_mm:
            c = to_blender(f)
            parts.append(grid_quad(c, grid, outward=c.mean(axis=0) - centroid))
        return _merge(parts)

    light_mm = [(x, y - LIGHT_OFFSET_MM, z) for (x, y, z) in _LIGHT]
    lv, lf = grid_quad(to_blender(light_mm), 1, outward=np.array([0.0, 0.0, -1.0]))

    geo = {
        "floor": (wall(_FLOOR), WHITE),
        "ceiling": (wall(_CEILING), WHITE),
        "back": (wall(_BACK), WHITE),
        "left": (wall(_LEFT), RED),
        "right": (wall(_RIGHT), GREEN),
        "short_block": (block(_SHORT), WHITE),
        "tall_block": (block(_TALL), WHITE),
        "light": ((lv, lf), BLACK),
    }
    out = {}
    for name in OBJECT_NAMES:
        (v, f), refl = geo[name]
        out[name] = {
            "vertices": v,
            "faces": f,
            "reflectance": refl.copy(),
            "emission": LIGHT_COLOR * LIGHT_STRENGTH if name == "light" else np.zeros(3),
        }
    out["camera"] = camera()
    return out


def face_normals(obj):
    """(F,3) unit normals of an object's quads (diagonal cross product)."""
    v = obj["vertices"][obj["faces"]]
    n = np.cross(v[:, 2] - v[:, 0], v[:, 3] - v[:, 1])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


if __name__ == "__main__":
    box = cornell_box()
    for name in OBJECT_NAMES:
        o = box[name]
        print(f"{name:12s} V={len(o['vertices']):4d} F={len(o['faces']):4d} "
              f"mean normal={face_normals(o).mean(axis=0).round(3)} refl={o['reflectance']} emit={o['emission']}")
    print("camera", box["camera"])
