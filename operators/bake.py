"""RADIOSITY_OT_bake: interactive (modal, worker thread, Esc cancels) and synchronous bakes."""
import bpy


class RADIOSITY_OT_bake(bpy.types.Operator):
    """Bake radiosity (global illumination of diffuse surfaces) into colour attributes"""

    bl_idname = "radiosity.bake"
    bl_label = "Bake Radiosity"
    bl_options = {"REGISTER", "UNDO"}

    _job = None
    _timer = None

    @classmethod
    def poll(cls, context):
        return context.scene is not None

    def _prepare(self, context):
        from . import job as jobmod

        try:
            job = jobmod.prepare(context, context.scene.radiosity)
        except jobmod.BakeError as e:
            self.report({"ERROR"}, str(e))
            return None
        for w in job.warnings:
            self.report({"WARNING"}, w)
        return job

    def _finish(self, context, job):
        from . import job as jobmod

        reported = set(job.info.get("_reported", ()))
        for w in job.warnings:
            if w not in reported:
                self.report({"WARNING"}, w)
        if job.cancelled:
            self.report({"INFO"}, "Radiosity bake cancelled; the scene is unchanged")
            return {"CANCELLED"}
        try:
            s = jobmod.finish(context, context.scene.radiosity, job)
        except jobmod.BakeError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, f"Radiosity baked into '{s['attribute']}' on {s['objects']} object(s) "
                              f"in {s['seconds']:.1f} s")
        return {"FINISHED"}

    def execute(self, context):
        job = self._prepare(context)
        if job is None:
            return {"CANCELLED"}
        job.info["_reported"] = list(job.warnings)
        job.run()
        return self._finish(context, job)

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        job = self._prepare(context)
        if job is None:
            return {"CANCELLED"}
        job.info["_reported"] = list(job.warnings)
        self._job = job
        wm = context.window_manager
        wm.progress_begin(0, 100)
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.modal_handler_add(self)
        job.start()
        self._status(context, "Radiosity: starting (Esc to cancel)")
        return {"RUNNING_MODAL"}

    def _status(self, context, text):
        if context.workspace is not None:
            context.workspace.status_text_set(text)

    def _cleanup(self, context):
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        self._status(context, None)

    def modal(self, context, event):
        job = self._job
        if event.type == "ESC" and event.value == "PRESS":
            job.cancel()
            self._status(context, "Radiosity: cancelling…")
        if event.type == "TIMER":
            for ev in job.poll():
                if ev.kind == "WARN":
                    self.report({"WARNING"}, ev.message)
                    job.info["_reported"].append(ev.message)
                pct = 100.0 * max(0.0, min(1.0, ev.fraction))
                context.window_manager.progress_update(pct)
                self._status(context, f"Radiosity: {ev.stage} {pct:.0f}%  {ev.message}  (Esc to cancel)")
            if job.done:
                self._cleanup(context)
                return self._finish(context, job)
        # Swallow input while solving: the scene must not change under the bake.
        return {"RUNNING_MODAL"}

    def cancel(self, context):
        # Blender is closing the window or file: stop the worker and write nothing.
        if self._job is not None:
            self._job.cancel()
            self._job.wait(5.0)
        self._cleanup(context)


classes = (RADIOSITY_OT_bake,)
