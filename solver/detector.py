"""Detector values R_i from camera pixel rays (Pattanaik & Mudur: R_i is the
detector-to-patch form factor).

A pixel at (x, y) on an image plane at unit distance carries the weight
dx dy / (1 + x^2 + y^2)^2 (solid angle times the detector's cosine); an
orthographic pixel carries its area. Each camera's weights sum to its `weight`,
so several views merge into one importance (Smits' constrained set of views).
The camera model follows Blender's (sensor fit, shift, pixel aspect).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .scene import Camera

MAX_RAYS_PER_CAMERA = 1 << 18  # importance needs coverage, not the render resolution


@dataclass
class CameraHits:
    triangle: np.ndarray  # (H,) input triangle hit
    bary: np.ndarray  # (H, 3) barycentric coordinates of the hit
    side: np.ndarray  # (H,) 0 = front side seen, 1 = back
    weight: np.ndarray  # (H,) detector weight / pi: the response to radiosity B is sum(weight * B)
    position: np.ndarray  # (H, 3)


def view_plane(cam: Camera):
    """Blender's view plane at unit distance (PERSP) or in metres (ORTHO): xmin, xmax, ymin, ymax."""
    rx, ry = cam.resolution
    ax, ay = cam.pixel_aspect
    ycor = ay / ax
    fit = cam.sensor_fit
    if fit == "AUTO":
        fit = "HORIZONTAL" if ax * rx >= ay * ry else "VERTICAL"
    sensor = cam.sensor_height if cam.sensor_fit == "VERTICAL" else cam.sensor_width
    viewfac = rx if fit == "HORIZONTAL" else ycor * ry
    size = cam.ortho_scale if cam.projection == "ORTHO" else sensor / cam.lens
    pix = size / viewfac
    xmin, ymin = -0.5 * rx, -0.5 * ycor * ry
    dx, dy = cam.shift_x * viewfac, cam.shift_y * viewfac
    return (xmin + dx) * pix, (-xmin + dx) * pix, (ymin + dy) * pix, (-ymin + dy) * pix


def camera_rays(cam: Camera):
    """World-space ray origins, directions and pixel weights (normalised to cam.weight)."""
    rx, ry = int(cam.resolution[0]), int(cam.resolution[1])
    if rx <= 0 or ry <= 0:
        raise ValueError("camera resolution must be positive")
    scale = max(1.0, np.sqrt(rx * ry / MAX_RAYS_PER_CAMERA))
    nx, ny = max(1, int(rx / scale)), max(1, int(ry / scale))
    x0, x1, y0, y1 = view_plane(cam)
    x = x0 + (np.arange(nx) + 0.5) / nx * (x1 - x0)
    y = y0 + (np.arange(ny) + 0.5) / ny * (y1 - y0)
    X, Y = np.meshgrid(x, y)
    X, Y = X.ravel(), Y.ravel()
    rot = np.asarray(cam.rotation, dtype=np.float64)
    pos = np.asarray(cam.position, dtype=np.float64)
    if cam.projection == "ORTHO":
        local_o = np.stack([X, Y, np.zeros_like(X)], 1)
        origins = pos + local_o @ rot.T
        dirs = np.tile(-rot[:, 2], (len(X), 1))
        w = np.ones_like(X)
    else:
        local_d = np.stack([X, Y, -np.ones_like(X)], 1)
        dirs = local_d @ rot.T
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        origins = np.tile(pos, (len(X), 1))
        w = 1.0 / (1 + X * X + Y * Y) ** 2
    w *= cam.weight / w.sum()
    return origins, dirs, w


def trace_detectors(cameras, caster, vertices, triangles) -> CameraHits:
    parts = []
    for cam in cameras:
        o, d, w = camera_rays(cam)
        prim, dist, u, v = caster.first_hit(o, d, tnear=max(cam.clip_start, 0.0))
        hit = prim >= 0
        tri = prim[hit].astype(np.int64)
        bary = np.stack([1 - u[hit] - v[hit], u[hit], v[hit]], 1)
        t = vertices[triangles[tri]]
        n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        side = (np.einsum("nc,nc->n", n, d[hit]) > 0).astype(np.int8)
        pos = o[hit] + d[hit] * dist[hit, None]
        parts.append((tri, bary, side, w[hit] / np.pi, pos))
    if not parts:
        z = np.zeros(0)
        return CameraHits(z.astype(np.int64), np.zeros((0, 3)), z.astype(np.int8), z, np.zeros((0, 3)))
    return CameraHits(*(np.concatenate(p) for p in zip(*parts)))


def seen_points(cameras, caster, positions, normals) -> np.ndarray:
    """(P,) bool: does some camera see the point's side directly (inside its view, facing it,
    nothing in between)? Pixel rays can miss a face seen in a sliver (through a door, at a
    grazing angle) whose vertices are still in the picture."""
    seen = np.zeros(len(positions), dtype=bool)
    for cam in cameras:
        rot = np.asarray(cam.rotation, dtype=np.float64)
        pos = np.asarray(cam.position, dtype=np.float64)
        local = (positions - pos) @ rot  # camera coordinates, looking along -Z
        depth = -local[:, 2]
        x0, x1, y0, y1 = view_plane(cam)
        if cam.projection == "ORTHO":
            x, y = local[:, 0], local[:, 1]
            eye = positions + depth[:, None] * rot[:, 2]  # the point's foot on the camera plane
        else:
            with np.errstate(divide="ignore", invalid="ignore"):
                x, y = local[:, 0] / depth, local[:, 1] / depth
            eye = np.broadcast_to(pos, positions.shape)
        inside = (depth > cam.clip_start) & (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
        inside &= np.einsum("nc,nc->n", normals, eye - positions) > 0
        idx = np.flatnonzero(inside & ~seen)
        if len(idx):
            seen[idx] = caster.visible(eye[idx], positions[idx], None, normals[idx])
    return seen
