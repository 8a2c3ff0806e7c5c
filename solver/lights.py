"""Direct light ("first shot") from Blender lights and the world, in Cycles' units.

Each function returns irradiance (W m^-2, RGB) at points on the side their
normals give. The unoccluded part is analytic (inverse square law, or the exact
contour form factor for area lights); shadow rays only estimate the visible
fraction, with stratified samples over the light's extent.
"""
from __future__ import annotations

import numpy as np

from .formfactor import point_polygon, regular_polygon
from .parallel import map_chunks, spans
from .scene import AreaLight, PointLight, SpotLight, SunLight

# points per chunk of work: CHUNK_RAYS / samples, at least MIN_CHUNK (bounds memory, keeps
# cancellation responsive, and gives the bake's threads several chunks)
CHUNK_RAYS = 1 << 16
MIN_CHUNK = 256


def area_radiance(light: AreaLight) -> np.ndarray:
    """Lambertian radiance of a Blender area light, one-sided (front = light's -Z): P / (pi A)."""
    area = light.size_x * light.size_y
    if light.shape in ("DISK", "ELLIPSE"):
        area *= np.pi / 4
    return np.asarray(light.power, dtype=np.float64) / (np.pi * max(area, 1e-300))


def spot_attenuation(light: SpotLight, to_point: np.ndarray) -> np.ndarray:
    """Cycles' spot cone: smoothstep falloff over the blend zone, 0 outside the cone."""
    cos_half = np.cos(light.spot_size / 2)
    smooth = (1 - cos_half) * light.spot_blend
    cos_a = to_point @ (np.asarray(light.direction) / np.linalg.norm(light.direction))
    t = np.clip((cos_a - cos_half) / smooth, 0.0, 1.0) if smooth > 0 else (cos_a > cos_half).astype(float)
    return np.where(cos_a > cos_half, t * t * (3 - 2 * t), 0.0)


def _disk_samples(m: int, rng) -> np.ndarray:
    """(m, 2) stratified points on the unit disk (concentric-free sunflower + jitter)."""
    k = np.arange(m) + rng.random(m) * 0.999
    r = np.sqrt(k / m)
    phi = k * np.pi * (3 - np.sqrt(5)) + rng.random() * 2 * np.pi
    return np.stack([r * np.cos(phi), r * np.sin(phi)], 1)


def _basis(w: np.ndarray):
    """Orthonormal (u, v) perpendicular to unit vectors w (N,3)."""
    a = np.where(np.abs(w[:, :1]) > 0.9, np.array([[0.0, 1.0, 0.0]]), np.array([[1.0, 0.0, 0.0]]))
    u = np.cross(w, a)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return u, np.cross(w, u)


def _point_like(light, pts, nrm, caster, m, rng):
    """Point and spot lights (docs/cycles-units.md).

    Radius 0: intensity P / (4 pi). Soft falloff (Blender's default): a disk of
    radius r facing the point with radiance P / (4 pi^2 r^2), integrated by
    stratified samples (horizon clip and per-ray spot cone included). Without soft
    falloff: a sphere, i.e. the inverse-square law with the sphere's extent in
    the shadow rays only.
    """
    pos = np.asarray(light.position, dtype=np.float64)
    power = np.asarray(light.power, dtype=np.float64)
    d = pos - pts
    dist = np.maximum(np.linalg.norm(d, axis=1), 1e-300)
    w = d / dist[:, None]
    spot = isinstance(light, SpotLight)
    if light.radius <= 0 or not light.soft_falloff:
        count = 1 if light.radius <= 0 else m
        scalar = np.maximum(np.einsum("nc,nc->n", nrm, w), 0) / dist ** 2 / (4 * np.pi)
        if spot:
            scalar *= spot_attenuation(light, -w)
        lit = np.flatnonzero(scalar > 0)
        if len(lit) and count:
            u, v = _basis(w[lit])
            s = _disk_samples(count, rng) * light.radius
            targets = pos + u[:, None] * s[None, :, :1] + v[:, None] * s[None, :, 1:]
            vis = caster.visible(np.repeat(pts[lit], count, 0), targets.reshape(-1, 3),
                                 np.repeat(nrm[lit], count, 0))
            scalar[lit] *= vis.reshape(-1, count).mean(axis=1)
        return scalar[:, None] * power[None, :]
    # soft falloff: E = P / (4 pi m) * sum_k max(0, n.w_k) * d / t_k^3 * a(w_k) * V_k
    ahead = np.einsum("nc,nc->n", nrm, w) > -light.radius / dist
    scalar = np.zeros(len(pts))
    lit = np.flatnonzero(ahead)
    if len(lit) == 0:
        return scalar[:, None] * power[None, :]
    u, v = _basis(w[lit])
    s = _disk_samples(m, rng) * light.radius
    targets = pos + u[:, None] * s[None, :, :1] + v[:, None] * s[None, :, 1:]  # (n, m, 3)
    t = targets - pts[lit, None, :]
    tl = np.linalg.norm(t, axis=2)
    wk = t / tl[..., None]
    contrib = np.maximum(np.einsum("nmc,nc->nm", wk, nrm[lit]), 0) * dist[lit, None] / tl ** 3
    if spot:
        contrib *= spot_attenuation(light, -wk.reshape(-1, 3)).reshape(contrib.shape)
    hit = np.flatnonzero(contrib.max(axis=1) > 0)
    if len(hit):
        vis = caster.visible(np.repeat(pts[lit[hit]], m, 0), targets[hit].reshape(-1, 3),
                             np.repeat(nrm[lit[hit]], m, 0)).reshape(-1, m)
        contrib[hit] *= vis
    scalar[lit] = contrib.mean(axis=1) / (4 * np.pi)
    return scalar[:, None] * power[None, :]


def _sun(light: SunLight, pts, nrm, caster, m, rng):
    """E = S * mean over the sun's disc of max(0, n.w) * V: S cos(theta) above the horizon."""
    to_sun = -np.asarray(light.direction, dtype=np.float64)
    to_sun /= np.linalg.norm(to_sun)
    count = 1 if light.angle <= 0 else m
    u, v = _basis(to_sun[None, :])
    s = _disk_samples(count, rng) * np.tan(light.angle / 2) if count > 1 else np.zeros((1, 2))
    dirs = to_sun + s[:, :1] * u + s[:, 1:] * v
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    cos = np.maximum(nrm @ dirs.T, 0)  # (n, count)
    lit = np.flatnonzero(cos.max(axis=1) > 0)
    if len(lit):
        esc = caster.escapes(np.repeat(pts[lit], count, 0), np.tile(dirs, (len(lit), 1)),
                             np.repeat(nrm[lit], count, 0)).reshape(-1, count)
        cos[lit] *= esc
    return np.asarray(light.strength, dtype=np.float64)[None, :] * cos.mean(axis=1)[:, None]


def area_polygon(light: AreaLight) -> np.ndarray:
    ax = np.asarray(light.axes, dtype=np.float64)
    c = np.asarray(light.position, dtype=np.float64)
    hx, hy = light.size_x / 2, light.size_y / 2
    if light.shape in ("DISK", "ELLIPSE"):
        return regular_polygon(c, ax[0], ax[1], hx, hy)
    return np.array([c - hx * ax[0] - hy * ax[1], c + hx * ax[0] - hy * ax[1],
                     c + hx * ax[0] + hy * ax[1], c - hx * ax[0] + hy * ax[1]])


def _area(light: AreaLight, pts, nrm, caster, m, rng):
    poly = area_polygon(light)
    normal = np.asarray(light.axes, dtype=np.float64)[2]
    front = (pts - light.position) @ normal > 0
    f = point_polygon(pts, nrm, np.broadcast_to(poly, (len(pts),) + poly.shape))
    e = np.pi * area_radiance(light)[None, :] * (f * front)[:, None]
    lit = np.flatnonzero(e.max(axis=1) > 0)
    if len(lit) == 0:
        return e
    s = _disk_samples(m, rng) if light.shape in ("DISK", "ELLIPSE") else (rng.random((m, 2)) * 2 - 1) * 0.999
    if light.shape not in ("DISK", "ELLIPSE"):  # stratify the square
        g = int(np.sqrt(m))
        if g * g == m:
            ij = np.stack(np.meshgrid(np.arange(g), np.arange(g)), -1).reshape(-1, 2)
            s = ((ij + rng.random((m, 2))) / g) * 2 - 1
    ax = np.asarray(light.axes, dtype=np.float64)
    targets = light.position + s[:, :1] * ax[0] * light.size_x / 2 + s[:, 1:] * ax[1] * light.size_y / 2
    # only the part of the light in front of the point contributes
    vis = caster.visible(np.repeat(pts[lit], m, 0), np.tile(targets, (len(lit), 1)), np.repeat(nrm[lit], m, 0),
                         np.tile(normal, (len(lit) * m, 1)))
    # each sample weighs what it carries (cos at the point x cos at the light / r^2): the
    # unoccluded integral is exact already, so this is the visible share of it
    d = np.tile(targets, (len(lit), 1)) - np.repeat(pts[lit], m, 0)
    d2 = np.maximum((d * d).sum(1), 1e-300)
    w = (np.maximum((d * np.repeat(nrm[lit], m, 0)).sum(1), 0) * np.maximum(-(d @ normal), 0) / (d2 * d2)).reshape(-1, m)
    frac = (vis.reshape(-1, m) * w).sum(1) / np.maximum(w.sum(1), 1e-300)
    e[lit] *= frac[:, None]
    return e


def cosine_directions(uv: np.ndarray, nrm: np.ndarray) -> np.ndarray:
    """(N, m, 3) cosine-distributed directions about normals nrm (N, 3) from unit-square samples
    uv (m, 2), shared by all points, or (N, m, 2), one set per point."""
    r, phi = np.sqrt(uv[..., 0]), 2 * np.pi * uv[..., 1]
    local = np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(np.maximum(0, 1 - uv[..., 0]))], -1)
    if local.ndim == 2:
        local = local[None]
    u, v = _basis(nrm)
    return local[..., :1] * u[:, None] + local[..., 1:2] * v[:, None] + local[..., 2:] * nrm[:, None]


def _environment(radiance, pts, nrm, caster, m, rng):
    """Uniform world: irradiance pi L times the cosine-weighted unoccluded fraction."""
    g = int(np.sqrt(m))
    m = g * g
    ij = np.stack(np.meshgrid(np.arange(g), np.arange(g)), -1).reshape(-1, 2)
    # jittered per point: one shared set would give every element the same error, and a
    # scene-wide error in the escaping share moves the level of all light (closure)
    uv = (ij[None] + rng.random((len(pts), m, 2))) / g
    dirs = cosine_directions(uv, nrm)
    esc = caster.escapes(np.repeat(pts, m, 0), dirs.reshape(-1, 3), np.repeat(nrm, m, 0))
    return np.pi * np.asarray(radiance)[None, :] * esc.reshape(-1, m).mean(axis=1)[:, None]


def direct_irradiance(pts, nrm, lights, environment, caster, rng, samples=16, reporter=None):
    """(N, 3) irradiance from all lights and the world at points `pts` with side normals `nrm`."""
    out = np.zeros((len(pts), 3))
    env = np.asarray(environment, dtype=np.float64)

    def chunk(k, span, gen):
        a, b = span
        p, n = pts[a:b], nrm[a:b]
        for light in lights:
            if isinstance(light, (PointLight, SpotLight)):
                out[a:b] += _point_like(light, p, n, caster, samples, gen)
            elif isinstance(light, SunLight):
                out[a:b] += _sun(light, p, n, caster, samples, gen)
            elif isinstance(light, AreaLight):
                out[a:b] += _area(light, p, n, caster, samples, gen)
        if env.max() > 0:
            out[a:b] += _environment(env, p, n, caster, samples, gen)
        if reporter is not None:
            reporter.check()

    map_chunks(chunk, spans(len(pts), max(MIN_CHUNK, CHUNK_RAYS // max(int(samples), 1))), rng, caster.threads)
    return out
