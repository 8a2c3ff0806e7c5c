"""The Cornell box (tests/scenes/cornell.py) as a solver Scene, with Cycles-style vertex bake points."""
from __future__ import annotations

import numpy as np

from solver import BakePoints, Camera, Scene
from tests.scenes.cornell import OBJECT_NAMES, cornell_box


def cornell_scene(with_camera=True):
    """Scene, corner BakePoints (every face corner at its vertex, the face's normal), and
    `vertex_of_corner` (C,) mapping each corner to a row of the per-object vertex table."""
    box = cornell_box()
    verts, faces, rho, emit, obj = [], [], [], [], []
    off = 0
    for k, name in enumerate(OBJECT_NAMES):
        o = box[name]
        verts.append(o["vertices"])
        faces.append(o["faces"] + off)
        rho += [o["reflectance"]] * len(o["faces"])
        emit += [o["emission"]] * len(o["faces"])
        obj += [k] * len(o["vertices"])
        off += len(o["vertices"])
    v = np.concatenate(verts)
    f = np.concatenate(faces)
    cams = []
    if with_camera:
        c = box["camera"]
        cams.append(Camera(position=c["position"], rotation=c["rotation"], resolution=tuple(c["resolution"]),
                           lens=c["lens"], sensor_width=c["sensor_width"], sensor_height=c["sensor_height"],
                           sensor_fit=c["sensor_fit"], clip_start=c["clip_start"]))
    scene = Scene.from_polygons(v, np.arange(len(f)) * 4, np.full(len(f), 4), f.ravel(), np.array(rho),
                                np.array(emit), detectors=cams)
    # corners: polygon p's corner c -> vertex f[p, c]; triangle: fan triangle holding that corner
    corner_vertex = f.ravel()
    corner_poly = np.repeat(np.arange(len(f)), 4)
    corner_slot = np.tile(np.arange(4), len(f))
    fan = np.clip(corner_slot - 1, 0, 1)  # corners 0,1 -> triangle 0; 2 -> 0 or 1; 3 -> triangle 1
    tri = 2 * corner_poly + fan
    t = scene.vertices[scene.triangles[tri]]
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    points = BakePoints(v[corner_vertex], n, tri)
    return scene, points, corner_vertex, np.array(obj), len(v)


def average_to_vertices(values, corner_vertex, n_vertices):
    """POINT domain as Cycles writes it: the mean of each vertex's corners."""
    out = np.zeros((n_vertices, values.shape[1]))
    np.add.at(out, corner_vertex, values)
    return out / np.bincount(corner_vertex, minlength=n_vertices)[:, None]
