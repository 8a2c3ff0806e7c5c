"""All of a bake's writes, or none: if writing fails half-way (disk full while packing an EXR, a
mesh that cannot take the attribute, ...), everything the writes changed is put back.

``atomic(finish)`` records, before ``finish`` runs, what a bake can change — the colour attribute
of each target mesh (values, type, domain, the active and render colour names, the ownership
property, and which attributes and UV maps it has), the pixels of every image of ours, the
targets' render visibility, material slots and custom properties, the view layer's material
override, the report file, the texture folder's files, and which data-blocks exist — and
restores all of it if ``finish`` raises. Data-blocks and image files created by the failed
writes are removed (an image file that was overwritten stays overwritten). The failure reaches
the user as one BakeError line.
"""
from __future__ import annotations

import functools
import os

import numpy as np

# attribute data type -> (the per-element property, its width, the numpy type foreach_get wants)
_LAYOUT = {"FLOAT_COLOR": ("color", 4, np.float32), "BYTE_COLOR": ("color", 4, np.float32),
           "FLOAT": ("value", 1, np.float32), "INT": ("value", 1, np.int32), "INT8": ("value", 1, np.int32),
           "BOOLEAN": ("value", 1, bool), "FLOAT_VECTOR": ("vector", 3, np.float32),
           "FLOAT2": ("vector", 2, np.float32), "INT32_2D": ("value", 2, np.int32),
           "QUATERNION": ("value", 4, np.float32), "FLOAT4X4": ("value", 16, np.float32)}
_COLLECTIONS = ("objects", "meshes", "images", "materials", "collections", "node_groups")


def _read_attribute(attr):
    prop, width, dtype = _LAYOUT.get(attr.data_type, (None, 0, None))
    if prop is None:
        return None
    buf = np.empty(len(attr.data) * width, dtype=dtype)
    attr.data.foreach_get(prop, buf)
    return buf


class _Mesh:
    """A target mesh: its attribute ``name`` (None for texture bakes), which attributes and UV maps
    it has, its active and render colours, its ownership property."""

    def __init__(self, mesh, name, owner_key):
        self.mesh, self.name, self.owner_key = mesh, name, owner_key
        self.names = {a.name for a in mesh.attributes}
        self.uv_maps = {u.name for u in mesh.uv_layers}
        attr = mesh.attributes.get(name) if name else None
        self.attr = None if attr is None else (attr.data_type, attr.domain, _read_attribute(attr))
        colors = mesh.color_attributes
        self.active = colors.active_color_name
        idx = colors.render_color_index
        self.render = colors[idx].name if 0 <= idx < len(colors) else None
        self.owner = mesh.get(owner_key)

    def restore(self):
        me = self.mesh
        for uv in [u.name for u in me.uv_layers if u.name not in self.uv_maps]:  # e.g. an unwrap made for the bake
            me.uv_layers.remove(me.uv_layers[uv])
        for extra in [a.name for a in me.attributes if a.name not in self.names and not a.name.startswith(".")]:
            me.attributes.remove(me.attributes[extra])
        now = me.attributes.get(self.name) if self.name else None
        if now is not None:
            me.attributes.remove(now)
        if self.attr is not None:
            data_type, domain, values = self.attr
            a = me.attributes.new(self.name, data_type, domain)
            if values is not None:
                a.data.foreach_set(_LAYOUT[data_type][0], values)
        colors = me.color_attributes
        if self.active is not None and colors.get(self.active) is not None:
            colors.active_color = colors[self.active]
        for i, a in enumerate(colors):
            if a.name == self.render:
                colors.render_color_index = i
        if self.owner is None:
            me.pop(self.owner_key, None)
        else:
            me[self.owner_key] = self.owner
        me.update()


class _Image:
    def __init__(self, image):
        self.image = image
        self.pointer = image.as_pointer()
        self.size = tuple(image.size)
        self.pixels = np.empty(len(image.pixels), dtype=np.float32)
        image.pixels.foreach_get(self.pixels)
        self.props = {k: image[k] for k in image.keys()}
        self.packed = image.packed_file is not None
        self.generated = (image.source, (image.generated_width, image.generated_height), image.use_generated_float)

    def restore(self, alive):
        img = self.image
        if self.pointer not in alive:  # replaced by a new image: nothing left to restore into
            return
        source, (gw, gh), gfloat = self.generated
        now = (img.source, (img.generated_width, img.generated_height), img.use_generated_float)
        if now != self.generated:  # the generated buffer the pixels go into (packing sets the source back)
            img.source = "GENERATED"
            img.generated_width, img.generated_height, img.use_generated_float = gw, gh, gfloat
        if tuple(img.size) != self.size:
            img.scale(*self.size)
        img.pixels.foreach_set(self.pixels)
        for k in list(img.keys()):
            if k not in self.props:
                del img[k]
        for k, v in self.props.items():
            img[k] = v
        if self.packed:
            img.pack()
        img.update()


class Snapshot:
    """What one bake's ``finish`` may change, recorded so ``restore`` can put it back."""

    def __init__(self, context, props, job):
        import bpy

        from . import writers

        # the report file, written next to the scene: put back (or removed) with it
        self.report_path = bpy.path.abspath(props.report_path) if props.report_path else ""
        self.report_before = None
        if self.report_path and os.path.isfile(self.report_path):
            with open(self.report_path, "rb") as f:
                self.report_before = f.read()

        self.ids = {c: {i.as_pointer() for i in getattr(bpy.data, c)} for c in _COLLECTIONS}
        name = job.info.get("attribute", "")
        self.meshes, self.images, self.hidden = [], [], []
        seen = set()
        for t in getattr(job, "targets", []):
            obj = bpy.data.objects.get(t.object_name)
            if obj is None:
                continue
            self.hidden.append((obj, obj.hide_render))
            texture = t.pixels is not None
            if texture:
                img = bpy.data.images.get(writers.image_name(t.object_name, name))
                if img is not None:
                    self.images.append(_Image(img))
            if obj.type == "MESH" and obj.data.name_full not in seen:
                seen.add(obj.data.name_full)
                self.meshes.append(_Mesh(obj.data, None if texture else name, writers.OWNER_KEY))
        # every image of ours, whatever its name: a re-bake rewrites them in place
        known = {im.pointer for im in self.images}
        self.images += [_Image(i) for i in bpy.data.images
                        if i.get(writers.IMAGE_OWNER_KEY) and i.as_pointer() not in known]
        self.view_layer = context.view_layer
        self.override = context.view_layer.material_override
        # the targets' material slots and custom properties (a preview switches slots)
        self.objects = [(obj, [(sl.link, sl.material) for sl in obj.material_slots],
                         {k: _plain(obj[k]) for k in obj.keys()}) for obj, _ in self.hidden]
        # image files a texture bake saves beside the .blend
        saving = getattr(props, "texture_output", "PACK") != "PACK" and getattr(props, "texture_folder", "")
        self.folder = bpy.path.abspath(props.texture_folder) if saving else ""
        self.folder_existed = bool(self.folder) and os.path.isdir(self.folder)
        self.files = set(os.listdir(self.folder)) if self.folder_existed else set()

    def restore(self):
        import bpy

        for m in self.meshes:
            m.restore()
        alive = {i.as_pointer() for i in bpy.data.images}
        for im in self.images:
            im.restore(alive)
        # assign only what differs: setting even an equal value stores a property that was unset
        for obj, hidden in self.hidden:
            if obj.hide_render != hidden:
                obj.hide_render = hidden
        if self.view_layer.material_override != self.override:
            self.view_layer.material_override = self.override
        for obj, slots, custom in self.objects:
            for sl, (link, mat) in zip(obj.material_slots, slots):
                if sl.link != link:
                    sl.link = link
                if sl.material != mat:
                    sl.material = mat
            for k in [k for k in obj.keys() if k not in custom]:
                del obj[k]
            for k, v in custom.items():
                if _plain(obj.get(k)) != v:
                    obj[k] = v
        for c in _COLLECTIONS:  # data-blocks the failed writes created
            coll = getattr(bpy.data, c)
            for i in [i for i in coll if i.as_pointer() not in self.ids[c]]:
                coll.remove(i)
        self._remove_new_files()
        if self.report_path:
            try:
                if self.report_before is None:
                    if os.path.isfile(self.report_path):
                        os.remove(self.report_path)
                else:
                    with open(self.report_path, "wb") as f:
                        f.write(self.report_before)
            except OSError:  # the disk that failed the write may fail this too; the scene is what matters
                pass


    def _remove_new_files(self):
        if not self.folder or not os.path.isdir(self.folder):
            return
        try:
            for name in set(os.listdir(self.folder)) - self.files:
                path = os.path.join(self.folder, name)
                if os.path.isfile(path):
                    os.remove(path)
            if not self.folder_existed and not os.listdir(self.folder):
                os.rmdir(self.folder)
        except OSError:  # as for the report: the scene is what matters
            pass


def _plain(v):
    """An ID property as plain Python (groups as dicts, arrays as lists), to compare and assign back."""
    if hasattr(v, "to_dict"):
        return v.to_dict()
    if hasattr(v, "to_list"):
        return v.to_list()
    return v


def atomic(finish):
    """Wrap ``finish(context, props, job)``: on any failure, restore the scene and raise one BakeError line."""

    @functools.wraps(finish)
    def run(context, props, job):
        from .job import BakeError

        if job.cancelled or job.error is not None or job.result is None:
            return finish(context, props, job)  # raises its own BakeError before writing anything
        snap = Snapshot(context, props, job)
        report = props.last_report
        try:
            return finish(context, props, job)
        except Exception as e:
            snap.restore()
            if props.last_report != report:
                props.last_report = report
            if isinstance(e, BakeError):
                raise
            why = f"{type(e).__name__}: {e}".splitlines()[0]
            raise BakeError(f"writing the bake failed ({why}); the scene is as it was") from e

    return run
