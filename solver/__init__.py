"""Radiosity Bake's solver: importance-driven hierarchical radiosity, free of bpy.

    from solver import Scene, BakePoints, Settings, bake
    result = bake(scene, points, Settings(), on_event=print, cancel=token)
    result.combined   # (P, 3) outgoing radiance at the bake points, emission included
    result.lighting   # (P, 3) irradiance / pi at the bake points
    result.report     # JSON-serialisable run report

The pipeline, one module per idea of the method: ``detector`` (camera pixel rays ->
R_i), ``lights`` (Blender lights in Cycles' units, first shot), ``formfactor``
(exact point-to-polygon form factors), ``visibility`` (batched embree rays),
``hierarchy`` (element quadtrees, push-pull), ``linking`` (links and the
refinement oracle), ``solve`` (the dual SPD solve), ``gather`` (final gather at
the bake points), ``report``.
"""
from .events import CancelToken, Cancelled, Event
from .scene import (AreaLight, BakePoints, Camera, PointLight, Scene, SceneError, Settings, SpotLight,
                    SunLight)
from .bake import BakeResult, bake

__all__ = [
    "AreaLight", "BakePoints", "BakeResult", "Camera", "CancelToken", "Cancelled", "Event", "PointLight",
    "Scene", "SceneError", "Settings", "SpotLight", "SunLight", "bake",
]
