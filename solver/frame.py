"""The scene's own frame: the solver works on the scene centred and divided by its diagonal.

A refinement round picks among links whose errors tie by symmetry, the gather compares
sources against thresholds, the contact cuts bin edges: choices that the last bit of a
float decides. The same room at 1 mm and at 10 km differs in exactly those bits, so without
a canonical frame it baked up to 1 % apart per point. In the frame, positions are snapped to
2^-32 of the diagonal and magnitudes (sizes, powers) to 30 significant bits; the rounding
left by scaling (~1e-16) then vanishes and the same scene at any size or position solves
bit for bit the same (unless a coordinate lies within 1e-16 of a grid step: ~1e-6 per
coordinate). Snapping moves geometry by at most 1.2e-10 of the diagonal, 500x below the
float32 precision embree traces at.

Radiance is scale-free; lights given in watts become watts per squared diagonal so that
irradiance P / (4 pi r^2) is unchanged; sun strength (W m^-2) and world radiance stay.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .scene import AreaLight, BakePoints, Camera, PointLight, Scene, SpotLight

GRID = 2.0 ** 32  # positions: steps per diagonal
MANTISSA_BITS = 30  # magnitudes: significant bits kept


def snap_magnitude(x):
    """x rounded to MANTISSA_BITS significant bits (exactly, in float64)."""
    m, e = np.frexp(np.asarray(x, dtype=np.float64))
    return np.ldexp(np.round(m * 2.0 ** MANTISSA_BITS) / 2.0 ** MANTISSA_BITS, e)


@dataclass(frozen=True)
class Frame:
    centre: np.ndarray  # (3,) world metres
    size: float  # metres per frame unit (the scene's diagonal)

    @classmethod
    def of(cls, vertices, triangles) -> "Frame":
        """The bounding box of the finite corners of the triangles: its centre and diagonal."""
        v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
        tris = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
        ids = np.unique(tris[(tris >= 0).all(1) & (tris < len(v)).all(1)]) if len(tris) else np.zeros(0, int)
        p = v[ids]
        p = p[np.isfinite(p).all(axis=1)]
        if not len(p):
            return cls(np.zeros(3), 1.0)
        lo, hi = p.min(axis=0), p.max(axis=0)
        size = float(np.linalg.norm(hi - lo))
        return cls(0.5 * (lo + hi), size if np.isfinite(size) and size > 0 else 1.0)

    def to_local(self, p):
        """World points (..., 3) in the frame, snapped to its grid (NaN/inf stay as they are)."""
        q = (np.asarray(p, dtype=np.float64) - self.centre) / self.size
        return np.round(q * GRID) / GRID

    def to_world(self, q):
        return np.asarray(q, dtype=np.float64) * self.size + self.centre

    def length(self, x):
        return float(snap_magnitude(x / self.size))

    def power(self, p):
        return snap_magnitude(np.asarray(p, dtype=np.float64) / self.size ** 2)

    def light(self, lt):
        if isinstance(lt, (PointLight, SpotLight)):
            return dataclasses.replace(lt, position=self.to_local(lt.position), power=self.power(lt.power),
                                       radius=self.length(lt.radius))
        if isinstance(lt, AreaLight):
            return dataclasses.replace(lt, position=self.to_local(lt.position), power=self.power(lt.power),
                                       size_x=self.length(lt.size_x), size_y=self.length(lt.size_y))
        return lt  # sun: a direction and an irradiance, both scale-free

    def camera(self, cam: Camera) -> Camera:
        return dataclasses.replace(cam, position=self.to_local(cam.position),
                                   ortho_scale=self.length(cam.ortho_scale),
                                   clip_start=self.length(cam.clip_start))

    def scene(self, s: Scene) -> Scene:
        return dataclasses.replace(s, vertices=self.to_local(s.vertices), lights=[self.light(l) for l in s.lights],
                                   detectors=[self.camera(c) for c in s.detectors])

    def points(self, p: BakePoints) -> BakePoints:
        return BakePoints(self.to_local(p.positions), p.normals, p.triangles)
