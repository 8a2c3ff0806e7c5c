"""Small scenes generated for the solver tests (numpy only)."""
from __future__ import annotations

import numpy as np

from solver import BakePoints, Camera, Scene


def grid_quad(origin, u, v, n):
    """An n x n grid of quads over the parallelogram origin + s u + t v: vertices, (n*n, 4) faces."""
    s = np.linspace(0, 1, n + 1)
    S, T = np.meshgrid(s, s, indexing="ij")
    verts = origin + S.reshape(-1, 1) * u + T.reshape(-1, 1) * v
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    faces = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], -1).reshape(-1, 4)
    return verts, faces


class Builder:
    """Collects quads/grids with per-face reflectance and emission into one Scene."""

    def __init__(self):
        self.verts, self.faces, self.rho, self.emit = [], [], [], []
        self.count = 0

    def grid(self, origin, u, v, n=1, rho=(0.5, 0.5, 0.5), emit=(0, 0, 0)):
        vv, ff = grid_quad(np.asarray(origin, float), np.asarray(u, float), np.asarray(v, float), n)
        self.verts.append(vv)
        self.faces.append(ff + self.count)
        self.count += len(vv)
        self.rho += [rho] * len(ff)
        self.emit += [emit] * len(ff)
        return self

    def box(self, lo, hi, n=1, rho=(0.5, 0.5, 0.5), emit=(0, 0, 0), inward=True):
        """Six faces of an axis-aligned box, normals pointing inward (or outward)."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        d = hi - lo
        X, Y, Z = np.diag(d)
        faces = [(lo, Y, X), (lo + Z, X, Y), (lo, X, Z), (lo + Y, Z, X), (lo, Z, Y), (lo + X, Y, Z)]
        for o, u, v in faces:
            if inward:
                self.grid(o, v, u, n, rho, emit)
            else:
                self.grid(o, u, v, n, rho, emit)
        return self

    def scene(self, **kw) -> Scene:
        faces = np.concatenate(self.faces)
        verts = np.concatenate(self.verts)
        return Scene.from_polygons(verts, np.arange(len(faces)) * 4, np.full(len(faces), 4), faces.ravel(),
                                   np.array(self.rho, float), np.array(self.emit, float), **kw)


def vertex_points(scene: Scene) -> BakePoints:
    """One bake point per triangle corner, with the triangle's normal (as Cycles bakes corners)."""
    t = scene.vertices[scene.triangles]
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return BakePoints(t.reshape(-1, 3), np.repeat(n, 3, axis=0), np.repeat(np.arange(len(t)), 3))


def centroid_points(scene: Scene) -> BakePoints:
    t = scene.vertices[scene.triangles]
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return BakePoints(t.mean(axis=1), n, np.arange(len(t)))


def look_at(position, target, up=(0, 0, 1)):
    """World-from-camera rotation for a camera at position looking at target (Blender: -Z forward, +Y up)."""
    f = np.asarray(target, float) - np.asarray(position, float)
    f /= np.linalg.norm(f)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    return np.stack([r, u, -f], axis=1)


def camera(position, target, res=(64, 64), lens=35.0):
    return Camera(position=np.asarray(position, float), rotation=look_at(position, target), resolution=res, lens=lens)
