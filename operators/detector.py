"""Blender cameras -> solver detectors (Camera), as the render would see them.

Views: the scene camera, or every camera in a collection; optionally each at several
frames of the animation (Smits' "constrained set of views"), merged by the solver.
"""
from __future__ import annotations

import numpy as np


def camera_detector(obj_eval, render):
    """One solver Camera from an evaluated camera object and the scene's render settings."""
    from ..solver import Camera

    cam = obj_eval.data
    m = np.array(obj_eval.matrix_world, dtype=np.float64)
    rot = m[:3, :3].copy()
    rot /= np.linalg.norm(rot, axis=0, keepdims=True)  # scale does not change what a camera sees
    pct = render.resolution_percentage / 100.0
    res = (max(1, int(render.resolution_x * pct)), max(1, int(render.resolution_y * pct)))
    return Camera(
        position=m[:3, 3].copy(), rotation=rot, resolution=res,
        projection="ORTHO" if cam.type == "ORTHO" else "PERSP",
        lens=float(cam.lens), sensor_width=float(cam.sensor_width), sensor_height=float(cam.sensor_height),
        sensor_fit=cam.sensor_fit, ortho_scale=float(cam.ortho_scale),
        shift_x=float(cam.shift_x), shift_y=float(cam.shift_y),
        pixel_aspect=(float(render.pixel_aspect_x), float(render.pixel_aspect_y)),
        clip_start=float(cam.clip_start))


def camera_objects(scene, settings):
    if settings.camera_source == "COLLECTION":
        coll = settings.camera_collection
        if coll is None:
            return []
        return [o for o in coll.all_objects if o.type == "CAMERA"]
    return [scene.camera] if scene.camera is not None else []


def export_detectors(context, settings, warn):
    """Cameras for the importance; [] when there is none. Restores the current frame."""
    scene = context.scene
    cams = camera_objects(scene, settings)
    if not cams:
        return []
    frames = [None]
    if settings.use_camera_frames:
        step = max(1, settings.camera_frame_step)
        frames = list(range(settings.camera_frame_start, settings.camera_frame_end + 1, step)) or \
            [settings.camera_frame_start]
    out = []
    frame0, sub0 = scene.frame_current, scene.frame_subframe
    try:
        for f in frames:
            if f is not None:
                scene.frame_set(f)
            depsgraph = context.evaluated_depsgraph_get()
            for obj in cams:
                ev = obj.evaluated_get(depsgraph)
                if ev.data.type == "PANO":
                    warn(f"camera '{obj.name}': panoramic cameras are not supported as detectors; skipped")
                    continue
                out.append(camera_detector(ev, scene.render))
    finally:
        if frames != [None]:
            scene.frame_set(frame0, subframe=sub0)
    weight = 1.0 / max(1, len(out))
    for c in out:
        c.weight = weight
    return out
