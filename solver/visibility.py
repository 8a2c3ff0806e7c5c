"""Batched ray casting with embree: occlusion between point pairs, first hits.

Embree works in float32, so the geometry is moved to its bounding-box centre and
scaled to unit diagonal before it is handed over; every offset and epsilon below
is relative to that diagonal, which keeps a millimetre model and a city block
equally robust.
"""
from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from embreex import mesh_construction, rtcore_scene

from .parallel import sharing_cores

# Relative to the scene diagonal: how far ray ends stay off the surfaces they
# start or end on (self-shadowing acne vs. leaks through walls that meet).
SURFACE_OFFSET = 2e-6
BATCH = 1 << 17


class RayCaster:
    def __init__(self, vertices: np.ndarray, triangles: np.ndarray, threads: int = 2):
        lo, hi = vertices.min(axis=0), vertices.max(axis=0)
        self.centre = (lo + hi) / 2
        self.diagonal = float(max(np.linalg.norm(hi - lo), 1e-30))
        tris = (vertices[triangles] - self.centre) / self.diagonal
        self._scene = rtcore_scene.EmbreeScene()
        self._mesh = mesh_construction.TriangleMesh(self._scene, tris.astype(np.float32))
        self.threads = max(1, int(threads))
        self._pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None
        self.rays_cast = 0
        self.seconds = 0.0  # wall time during which an embree call was running (from any thread)
        self._count_lock = threading.Lock()
        self._active = 0
        self._since = 0.0
        self.offset = SURFACE_OFFSET * self.diagonal  # metres

    def _begin(self, n):
        with self._count_lock:
            self.rays_cast += n
            if self._active == 0:
                self._since = time.perf_counter()
            self._active += 1

    def _end(self):
        with self._count_lock:
            self._active -= 1
            if self._active == 0:
                self.seconds += time.perf_counter() - self._since

    def _run(self, origins, dirs, dists, query):
        """Normalised float32 rays, split over the threads (embree releases the GIL)."""
        n = len(origins)
        out = np.empty(n, dtype=np.int32)
        if n == 0:
            return out
        self._begin(n)
        try:
            self._cast(origins, dirs, dists, query, out)
        finally:
            self._end()
        return out

    def _cast(self, origins, dirs, dists, query, out):
        n = len(origins)
        o = ((origins - self.centre) / self.diagonal).astype(np.float32)
        d = dirs.astype(np.float32)
        t = None if dists is None else (dists / self.diagonal).astype(np.float32)

        def work(a, b):
            kw = {} if t is None else {"dists": np.ascontiguousarray(t[a:b])}
            out[a:b] = self._scene.run(np.ascontiguousarray(o[a:b]), np.ascontiguousarray(d[a:b]),
                                       query=query, **kw)

        chunks = [(a, min(a + BATCH, n)) for a in range(0, n, BATCH)]
        # (on a pool thread the other cores run the batch's other chunks: cast here)
        if self._pool is None or sharing_cores() or len(chunks) == 1 and n < 4096:
            for a, b in chunks:
                work(a, b)
        else:
            if len(chunks) < self.threads:  # split a single batch so both threads work
                step = -(-n // self.threads)
                chunks = [(a, min(a + step, n)) for a in range(0, n, step)]
            list(self._pool.map(lambda ab: work(*ab), chunks))

    def visible(self, origins: np.ndarray, targets: np.ndarray, origin_normals=None, target_normals=None):
        """(N,) bool: is the open segment origin->target free of geometry?

        Both ends are pushed off their surfaces along the given (side-facing)
        normals and the segment is shortened by the offset, so a ray never hits
        the faces it joins.
        """
        o = origins if origin_normals is None else origins + origin_normals * self.offset
        t = targets if target_normals is None else targets + target_normals * self.offset
        d = t - o
        dist = np.sqrt(np.einsum("nc,nc->n", d, d))
        ok = dist > 3 * self.offset
        dirs = d * (1.0 / np.maximum(dist, 1e-300))[:, None]
        if not ok.all():
            dirs[~ok] = (0.0, 0.0, 1.0)
        tmax = np.maximum(dist - self.offset, 0.0)
        hit = self._run(o, dirs, tmax, "OCCLUDED")
        return (hit < 0) | ~ok

    def escapes(self, origins: np.ndarray, dirs: np.ndarray, origin_normals=None):
        """(N,) bool: does the ray leave the scene without a hit (environment visible)?"""
        o = origins if origin_normals is None else origins + origin_normals * self.offset
        hit = self._run(o, dirs, None, "OCCLUDED")
        return hit < 0

    def first_hit(self, origins: np.ndarray, dirs: np.ndarray, tnear: float = 0.0):
        """Closest hits: (triangle index or -1, distance in metres, barycentric u, v)."""
        n = len(origins)
        self._begin(n)
        o = ((origins + dirs * tnear - self.centre) / self.diagonal).astype(np.float32)
        d = dirs.astype(np.float32)
        prim = np.empty(n, np.int32)
        tfar = np.empty(n, np.float64)
        u = np.empty(n, np.float64)
        v = np.empty(n, np.float64)

        def work(a, b):
            r = self._scene.run(np.ascontiguousarray(o[a:b]), np.ascontiguousarray(d[a:b]), output=1)
            prim[a:b] = r["primID"]
            tfar[a:b] = r["tfar"]
            u[a:b] = r["u"]
            v[a:b] = r["v"]

        step = max(1, min(BATCH, -(-n // self.threads)))
        chunks = [(a, min(a + step, n)) for a in range(0, n, step)]
        try:
            if self._pool is None:
                for c in chunks:
                    work(*c)
            else:
                list(self._pool.map(lambda ab: work(*ab), chunks))
        finally:
            self._end()
        return prim, tfar * self.diagonal + tnear, u, v

    def close(self):
        if self._pool is not None:
            self._pool.shutdown(wait=False)
