"""Scene input for the solver: plain numpy arrays in world space (metres).

Radiometric conventions follow Cycles so a bake can be compared with and mixed
into a Cycles render:

* ``emission`` is emitted *radiance* (W m^-2 sr^-1) and a mesh emits from both
  sides; a diffuse surface's radiosity is ``B = pi * L``.
* surfaces reflect on both sides; the "front" of a triangle is the side its
  normal ``(v1 - v0) x (v2 - v0)`` points to.
* lights carry Blender's own parameters (power in W, sun strength in W m^-2);
  ``solver.lights`` converts them exactly as Cycles does.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


class SceneError(ValueError):
    """The input cannot be baked; the message is one line meant for the user."""


@dataclass
class PointLight:
    position: np.ndarray  # (3,) metres
    power: np.ndarray  # (3,) W, Blender's colour * power
    radius: float = 0.0  # metres (Blender's "Radius", soft size)
    soft_falloff: bool = True  # Blender's use_soft_falloff: a disk facing the point (else a sphere)


@dataclass
class SpotLight:
    position: np.ndarray  # (3,) metres
    direction: np.ndarray  # (3,) unit vector the spot points along (Blender local -Z)
    power: np.ndarray  # (3,) W
    radius: float = 0.0
    spot_size: float = np.pi / 4  # full cone angle, radians
    spot_blend: float = 0.15
    soft_falloff: bool = True


@dataclass
class SunLight:
    direction: np.ndarray  # (3,) unit vector the light travels along (Blender local -Z)
    strength: np.ndarray  # (3,) W m^-2, Blender's colour * strength (irradiance at normal incidence)
    angle: float = 0.0  # angular diameter, radians


@dataclass
class AreaLight:
    position: np.ndarray  # (3,) centre, metres
    axes: np.ndarray  # (3, 3) rows: local x axis, local y axis, emission normal (Blender local -Z), world space
    power: np.ndarray  # (3,) W
    shape: str = "SQUARE"  # SQUARE, RECTANGLE, DISK, ELLIPSE
    size_x: float = 1.0  # metres (world scale applied)
    size_y: float = 1.0


@dataclass
class Camera:
    """A detector: Blender's camera model (sensor fit, shift, orthographic)."""

    position: np.ndarray  # (3,) metres
    rotation: np.ndarray  # (3, 3) world-from-camera; camera looks along -Z, +Y is up
    resolution: tuple[int, int] = (64, 64)  # pixels (x, y), after the percentage
    projection: str = "PERSP"  # PERSP or ORTHO
    lens: float = 50.0  # mm, PERSP only
    sensor_width: float = 36.0  # mm
    sensor_height: float = 24.0  # mm
    sensor_fit: str = "AUTO"  # AUTO, HORIZONTAL, VERTICAL
    ortho_scale: float = 7.0  # metres, ORTHO only
    shift_x: float = 0.0  # fraction of the larger image dimension
    shift_y: float = 0.0
    pixel_aspect: tuple[float, float] = (1.0, 1.0)
    clip_start: float = 1e-4
    weight: float = 1.0  # relative weight of this view among several detectors


@dataclass
class Scene:
    vertices: np.ndarray  # (V, 3) float64 metres
    triangles: np.ndarray  # (T, 3) int: indices into vertices
    reflectance: np.ndarray  # (T, 3) diffuse albedo RGB in [0, 1)
    emission: np.ndarray  # (T, 3) emitted radiance RGB, W m^-2 sr^-1, both sides
    lights: list = field(default_factory=list)  # PointLight | SpotLight | SunLight | AreaLight
    environment: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (3,) world radiance
    detectors: list = field(default_factory=list)  # Camera
    triangle_face: np.ndarray | None = None  # (T,) input polygon index of each triangle

    @classmethod
    def from_polygons(cls, vertices, loop_start, loop_total, loop_vertices, reflectance, emission, **kw):
        """Fan-triangulate polygons; per-polygon reflectance/emission (P, 3) are spread to triangles."""
        loop_start = np.asarray(loop_start, dtype=np.int64)
        loop_total = np.asarray(loop_total, dtype=np.int64)
        loop_vertices = np.asarray(loop_vertices, dtype=np.int64)
        ntri = np.maximum(loop_total - 2, 0)
        face = np.repeat(np.arange(len(loop_total)), ntri)
        k = np.arange(ntri.sum()) - np.repeat(np.cumsum(ntri) - ntri, ntri)
        base = loop_start[face]
        tris = np.stack([loop_vertices[base], loop_vertices[base + k + 1], loop_vertices[base + k + 2]], axis=1)
        return cls(
            vertices=np.asarray(vertices, dtype=np.float64),
            triangles=tris,
            reflectance=np.asarray(reflectance, dtype=np.float64)[face],
            emission=np.asarray(emission, dtype=np.float64)[face],
            triangle_face=face,
            **kw,
        )


@dataclass
class BakePoints:
    """Where the bake writes: a surface point, the normal of the side written, and its triangle."""

    positions: np.ndarray  # (P, 3) metres
    normals: np.ndarray  # (P, 3) unit; the written side (Cycles: the face normal)
    triangles: np.ndarray  # (P,) int index into Scene.triangles of the face the point lies on


@dataclass
class Settings:
    use_importance: bool = True  # refine where the detectors look (Smits 92); off: view-independent
    # with importance, the final gather runs only at points a camera sees (elsewhere the elements'
    # values stand, as they change no detector response); True gathers every point
    gather_unseen: bool = False
    # the bake writes the mean of the corners at one position (Blender's POINT domain, as Cycles'
    # vertex bake), so the estimate's noise part is that of the means; False: each point is written
    average_corners: bool = True
    # target relative error at the bake points (in view, with importance): refinement stops when the
    # last round's change puts the estimate of what the hierarchy leaves (estimate.py) at or under it
    error_threshold: float = 0.01
    # budgets, held to the memory available when the bake starts (solver.budget); 0 = the memory decides
    max_elements: int = 0  # element budget; refinement stops there and the report says so
    max_links: int = 0  # link budget (links take most of the memory)
    time_limit: float = 0.0  # seconds for refinement, 0 = none
    seed: int = 0  # all sampling is deterministic given the seed
    threads: int = 2  # threads for ray casting and the chunks of numpy work (solver.parallel)


def _shape(name, a, shape, kind="f"):
    """a as an array of ``shape`` (None = any length), or a SceneError naming it."""
    try:
        arr = np.asarray(a, dtype=np.float64 if kind == "f" else np.int64)
    except (TypeError, ValueError):
        raise SceneError(f"{name} must be numeric") from None
    if arr.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, arr.shape)):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise SceneError(f"{name} has shape {arr.shape}, expected {want}")
    return arr


def _positive(name, x, allow_zero=False):
    ok = isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool) and np.isfinite(x) \
        and (x >= 0 if allow_zero else x > 0)
    if not ok:
        raise SceneError(f"{name} must be a finite number {'>=' if allow_zero else '>'} 0 (got {x!r})")


def check_camera(cam: Camera, k: int):
    """One-line SceneError for a camera the detectors cannot use (before any work)."""
    name = f"camera {k}"
    res = cam.resolution
    if len(res) != 2 or not all(isinstance(r, (int, np.integer)) and r >= 1 for r in res):
        raise SceneError(f"{name}: resolution must be two whole numbers >= 1 (got {tuple(res)!r})")
    if cam.projection not in ("PERSP", "ORTHO"):
        raise SceneError(f"{name}: projection {cam.projection!r} is not PERSP or ORTHO")
    if cam.projection == "PERSP":
        _positive(f"{name}: lens", cam.lens)
    else:
        _positive(f"{name}: ortho_scale", cam.ortho_scale)
    _positive(f"{name}: sensor_width", cam.sensor_width)
    _positive(f"{name}: sensor_height", cam.sensor_height)
    if cam.sensor_fit not in ("AUTO", "HORIZONTAL", "VERTICAL"):
        raise SceneError(f"{name}: sensor_fit {cam.sensor_fit!r} is not AUTO, HORIZONTAL or VERTICAL")
    for a in cam.pixel_aspect:
        _positive(f"{name}: pixel_aspect", a)
    _positive(f"{name}: weight", cam.weight, allow_zero=True)
    if not (np.isfinite(_shape(f"{name}: position", cam.position, (3,))).all()
            and np.isfinite(_shape(f"{name}: rotation", cam.rotation, (3, 3))).all()):
        raise SceneError(f"{name}: position or rotation is not finite")


def check_input(scene: Scene, points: BakePoints):
    """Array shapes of the scene and the bake points agree; every camera is usable. One-line SceneError."""
    _shape("vertices", scene.vertices, (None, 3))
    t = len(_shape("triangles", scene.triangles, (None, 3), "i"))
    _shape("reflectance", scene.reflectance, (t, 3))
    _shape("emission", scene.emission, (t, 3))
    _shape("environment", scene.environment, (3,))
    p = len(_shape("bake points: positions", points.positions, (None, 3)))
    _shape("bake points: normals", points.normals, (p, 3))
    _shape("bake points: triangles", points.triangles, (p,), "i")
    for k, cam in enumerate(scene.detectors):
        check_camera(cam, k)
