"""One bake from start to end, shared by the operator (modal and synchronous) and the CLI.

    job = prepare(context, scene.radiosity)   # main thread: export, checks; nothing written
    job.run() / job.start() + job.poll()      # the solver, here or in a worker thread (never touches bpy)
    summary = finish(context, scene.radiosity, job)   # main thread: writes, only after success

A failed or cancelled job writes nothing, so the scene stays exactly as it was.
"""
from __future__ import annotations

import json
import os
import queue
import threading
import time
import traceback

import numpy as np

from . import detector, export, lights, rollback, writers


class BakeError(Exception):
    """The bake cannot run or did not succeed; one line for the user."""


def bake_objects(context, props):
    view_layer = context.view_layer
    scene = context.scene
    visible = export.render_visible_collections(scene, view_layer)
    meshes = [o for o in view_layer.objects if o.type == "MESH" and export.is_render_visible(o, visible)]
    if props.selection == "SELECTED":
        chosen = [o for o in meshes if o.select_get(view_layer=view_layer)]
        if chosen:
            return chosen
    return meshes


class BakeJob:
    def __init__(self, scene, points, settings, exported, warnings, info):
        self.scene = scene
        self.points = points
        self.settings = settings
        self.targets = exported.targets
        self.warnings = list(warnings)  # export-time warnings, then solver WARN events
        self.info = info
        self.events = queue.Queue()
        self.result = None
        self.refined = None  # (meshes, info) from solver.refined when the output is REFINED
        self.texture = None  # texture.TexturePlan for texture bakes (images filled by run())
        self.uv_created = {}  # texture bakes: {object name: (L, 2)} RadiosityUV unwraps to add on success
        self.refined_triangles = None  # per target: its Scene.triangles indices (REFINED)
        self.refined_normals = None  # per target: None or its triangles' smooth corner normals (REFINED)
        self.error = None
        self.cancelled = False
        self.seconds = 0.0
        self._token = None
        self._thread = None
        self._done = threading.Event()

    # -- running ---------------------------------------------------------------------------------
    def run(self, on_event=None):
        """Solve in this thread; afterwards exactly one of result / error / cancelled is set."""
        from ..solver import CancelToken, Cancelled, SceneError, bake

        if self._token is None:
            self._token = CancelToken()

        def on(ev):
            self.events.put(ev)
            if ev.kind == "WARN" and ev.message not in self.warnings:
                self.warnings.append(ev.message)
            if on_event is not None:
                on_event(ev)

        t0 = time.perf_counter()
        try:
            result = bake(self.scene, self.points, self.settings, on_event=on, cancel=self._token)
            values = np.asarray(result.combined if self.info["quantity"] == "COMBINED" else result.lighting)
            if values.shape != (len(self.points.positions), 3) or not np.all(np.isfinite(values)):
                raise BakeError(f"solver returned {values.shape} values with non-finite entries; nothing written")
            if self.info.get("output_mesh") == "REFINED":
                from . import refined
                self.refined = refined.solve(self, result, on, self._token)
            if self.texture is not None:
                self.texture.evaluate(result, on, self._token)
            self.result = result
        except Cancelled:
            self.cancelled = True
        except (SceneError, BakeError) as e:
            self.error = str(e).splitlines()[0] if str(e) else type(e).__name__
        except Exception as e:  # a solver bug must not take Blender down; keep the traceback for the console
            traceback.print_exc()
            self.error = f"solver failed: {type(e).__name__}: {e}".splitlines()[0]
        finally:
            self.seconds = time.perf_counter() - t0
            self._done.set()

    def start(self):
        """Solve in a worker thread; poll() / done from the main thread."""
        from ..solver import CancelToken

        self._token = CancelToken()
        self._thread = threading.Thread(target=self.run, name="radiosity-bake", daemon=True)
        self._thread.start()

    def cancel(self):
        if self._token is not None:
            self._token.cancel()

    @property
    def done(self) -> bool:
        return self._done.is_set()

    def wait(self, timeout=None) -> bool:
        return self._done.wait(timeout)

    def poll(self):
        """Events that arrived since the last call."""
        out = []
        while True:
            try:
                out.append(self.events.get_nowait())
            except queue.Empty:
                return out


def prepare(context, props) -> BakeJob:
    """Export the scene and check everything that can be checked before solving; writes nothing.

    Refined meshes this add-on made stay out of the bake; originals it hid from render stay in.
    """
    from . import refined

    msg = refined.check(props)
    if msg:
        raise BakeError(msg)
    with refined.transport_view(context.scene):
        job = _prepare(context, props)
    job.info["output_mesh"] = props.output_mesh
    if props.output_mesh == "REFINED":
        job.info["face_budget"] = int(props.face_budget)
        job.info["inspect"] = bool(props.use_inspection)
        refined.plan(job)  # each target's triangles and smooth corner normals
    return job


def _prepare(context, props) -> BakeJob:
    from .. import solver

    texture = props.target == "TEXTURE"
    if context.mode not in ("OBJECT", "PAINT_VERTEX"):
        raise BakeError("switch to Object Mode before baking")
    name = props.attribute_name.strip()
    if not name:
        raise BakeError("the attribute name is empty")

    warnings = []

    def warn(msg):
        if msg not in warnings:
            warnings.append(msg)

    objs = bake_objects(context, props)
    uv_created = {}
    if not objs:
        raise BakeError("no render-visible mesh to bake")
    for o in objs:
        msg = export.unwritable(o)  # linked library data: nothing can be written
        if msg:
            raise BakeError(msg)
        if texture:
            msg = texture_checks(context, props, o, uv_created)
        else:
            msg = writers.conflict(o.data, name, props.overwrite)
        if msg:
            raise BakeError(msg)

    cameras = []
    use_importance = props.use_importance
    if use_importance:
        cameras = detector.export_detectors(context, props, warn)
        if not cameras:
            warn("no camera: importance is off, the bake is view-independent")
            use_importance = False

    depsgraph = context.evaluated_depsgraph_get()
    tex = {"uv_map": props.uv_map.strip() or None, "uvs": uv_created} if texture else None
    wm = context.window_manager  # the cursor's progress while the main thread exports
    wm.progress_begin(0.0, 1.0)
    try:
        ex = export.export_geometry(depsgraph, context.scene, context.view_layer, objs, texture=tex,
                                    progress=wm.progress_update)
    finally:
        wm.progress_end()
    for w in ex.warnings:
        warn(w)
    if not ex.targets:
        raise BakeError("none of the meshes to bake can be baked: " + "; ".join(ex.warnings[-1:]))
    light_list = lights.export_lights(depsgraph, context.scene, context.view_layer, warn)
    environment = lights.export_world(context.scene, warn)

    emits = (ex.emission.max(initial=0.0) > 0 or environment.max() > 0 or
             any(np.max(getattr(l, "power", getattr(l, "strength", 0.0))) > 0 for l in light_list))
    if not emits:
        raise BakeError("nothing emits light: no emissive material, light or world colour")

    scene = solver.Scene(vertices=ex.vertices, triangles=ex.triangles, reflectance=ex.reflectance,
                         emission=ex.emission, lights=light_list, environment=environment,
                         detectors=cameras, triangle_face=ex.triangle_face)
    points = solver.BakePoints(positions=ex.positions, normals=ex.normals, triangles=ex.point_triangles)
    # lightmaps place their gather points adaptively where values change, which element values do
    # in steps at every element edge: texture bakes gather everywhere
    gather_unseen = bool(props.gather_unseen) or texture
    settings = solver.Settings(use_importance=use_importance, gather_unseen=gather_unseen,
                               average_corners=not texture and props.domain == "POINT",
                               error_threshold=float(props.error_threshold),
                               max_elements=int(props.max_elements),
                               max_links=int(props.max_links), time_limit=float(props.time_limit),
                               threads=int(props.threads) or (os.cpu_count() or 2))
    info = {
        "target": props.target, "quantity": props.quantity, "attribute": name, "domain": props.domain,
        "texture_margin": props.texture_margin,
        "objects": [t.object_name for t in ex.targets], "points": int(len(ex.positions)),
        "triangles": int(len(ex.triangles)), "lights": len(light_list), "cameras": len(cameras),
        "use_importance": use_importance,
        "gather_unseen": gather_unseen,
    }
    plan = None
    if texture:
        from . import texture as texmod
        plan = texmod.plan(context, props, ex.targets)
        points = plan.first_points
        info["points"] = int(len(points.positions))
        info["images"] = [im.name for im in plan.images]
    job = BakeJob(scene, points, settings, ex, warnings, info)
    job.texture, job.uv_created = plan, uv_created
    return job


def texture_checks(context, props, obj, uv_created) -> str | None:
    """A texture bake's checks on one object (UV map, image and file names); an unwrap into
    ``uv_created`` when the object has no UV map and the settings ask for one."""
    import bpy

    from . import texture as texmod

    uv_map = props.uv_map.strip()
    if texmod.needs_uv(obj, uv_map):
        if props.texture_unwrap == "NONE":
            return (f"object '{obj.name}' has no UV map {uv_map!r}" if uv_map else
                    f"object '{obj.name}' has no UV map; add one, choose Create UV Map, or bake to a Color Attribute")
        uv_created[obj.name] = texmod.unwrap(context, obj, props.texture_unwrap)
    img_name = texmod.image_names(props, [obj.name])[obj.name]
    msg = writers.image_conflict(img_name, props.overwrite)
    if msg or props.texture_output == "PACK":
        return msg
    folder = bpy.path.abspath(props.texture_folder)
    return writers.file_conflict(os.path.join(folder, img_name + writers.EXTENSIONS[props.texture_output]),
                                 props.overwrite)


def _find(report, *names):
    """First of ``names`` in the report or its 'totals' section."""
    for section in (report, report.get("totals", {}) if isinstance(report, dict) else {}):
        if isinstance(section, dict):
            for n in names:
                if n in section:
                    return section[n]
    return None


def summarize(job) -> dict:
    """The figures the panel shows, from the solver's report."""
    rep = job.result.report if job.result is not None else {}
    skipped = _find(rep, "skipped")
    if isinstance(skipped, dict):
        skipped = [f"{k}: {v}" for k, v in skipped.items()]
    skipped = [f"{s['what']} ({s['why']})" if isinstance(s, dict) and "what" in s else str(s)
               for s in (skipped or [])]
    resp = _find(rep, "detector_response")
    if isinstance(resp, dict):
        resp = [resp.get("E_Psi"), resp.get("R_B")] if {"E_Psi", "R_B"} <= set(resp) else list(resp.values())[:2]
    return {
        "seconds": round(job.seconds, 3),
        "elements": _find(rep, "elements"),
        "links": _find(rep, "links"),
        "rays": _find(rep, "rays", "rays_cast"),
        "error": _find(rep, "estimated_error", "error"),
        "detector_response": resp,
        "skipped": skipped or [],
        "warnings": list(job.warnings),
        "objects": len(job.targets),
        "points": job.info["points"],
        "quantity": job.info["quantity"],
        "attribute": job.info["attribute"],
        "use_importance": job.info["use_importance"],
        "gather_unseen": job.info.get("gather_unseen", False),
    }


@rollback.atomic  # a failed write puts back what it changed: nothing half-written
def finish(context, props, job) -> dict:
    """Write the solved values (main thread). Raises BakeError, writing nothing, if the job did not succeed."""
    import bpy

    if job.cancelled:
        raise BakeError("bake cancelled; the scene is unchanged")
    if job.error is not None:
        raise BakeError(job.error)
    values = np.asarray(job.result.combined if job.info["quantity"] == "COMBINED" else job.result.lighting)
    summary = summarize(job)
    refined_output = job.info.get("output_mesh") == "REFINED"
    if refined_output:  # new objects; the originals keep their data
        from . import refined
        refined.write(context, props, job, summary)
    report_path = bpy.path.abspath(props.report_path) if props.report_path else ""
    if report_path:
        with open(report_path, "w") as f:
            json.dump({"summary": summary, "export": job.info, "solver": job.result.report}, f, indent=1,
                      default=_json_default)
    for t in [] if refined_output else job.targets:
        obj = bpy.data.objects.get(t.object_name)
        if t.texels is not None:
            continue  # texture targets: written below, one image per object or one atlas
        if obj is None or obj.type != "MESH" or len(obj.data.loops) != t.stop - t.start:
            summary["warnings"].append(f"object '{t.object_name}' changed during the bake; not written")
            continue
        vals = writers.to_domain(values[t.start:t.stop], t.corner_vertex, t.num_vertices, job.info["domain"])
        writers.write_color_attribute(obj.data, job.info["attribute"], job.info["domain"], vals)
    if job.texture is not None:
        from . import texture as texmod
        summary["files"] = texmod.write(context, props, job.texture, job.uv_created)
        summary["texture"] = job.texture.stats
    if props.use_preview_material and not texture_target(job):
        from . import preview
        preview.set_preview(context.view_layer, True, job.info["attribute"])
    if refined_output:
        refined.replace_previous(job)
    props.last_report = json.dumps(summary, default=_json_default)
    return summary


def texture_target(job) -> bool:
    return job.info.get("target") == "TEXTURE"


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    return str(o)
