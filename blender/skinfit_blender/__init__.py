"""skinfit for Blender: turns an animated mesh (shape keys, modifiers, simulations, caches —
whatever the evaluated mesh shows) into an armature, vertex-group weights and an action, by
running the `skinfit` binary on the frames.

With Keep Armature, a skinned mesh's shape keys become new bones on the armature it already
has instead (`skinfit compress --keep-skeleton`, see keep.py).

Object ▸ Animation ▸ Convert to Skinned (skinfit), or the skinfit tab of the 3D view's sidebar.
From a script, `bpy.ops.object.skinfit_convert('EXEC_DEFAULT', bones=20, …)` runs to the end
synchronously; from the UI it runs in the background with a progress bar (Esc cancels).
"""

bl_info = {
    "name": "skinfit: Convert to Skinned",
    "author": "skinfit contributors",
    "version": (0, 1, 0),
    "blender": (3, 4, 0),
    "location": "Object ▸ Animation ▸ Convert to Skinned (skinfit); View3D ▸ Sidebar ▸ skinfit",
    "description": "Mesh animation to armature, weights and bone keys, with the skinfit binary",
    "category": "Animation",
}

import json
import os
import shutil
import tempfile
import time
import traceback

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from . import export, glb, keep, rig, runner

_METHODS = [
    ("reduced", "Reduced", "Alternating least squares in a reduced trajectory basis (skinfit's default)"),
    ("linear", "Linear", "Plain alternating least squares"),
    ("lbfgs", "L-BFGS", "L-BFGS on weights and bones together"),
    ("both", "Linear + L-BFGS", "Linear method, then L-BFGS refinement"),
]
# how the number of bones is chosen: given, or the fewest that meet an error bound
_BUDGETS = [
    ("BONES", "Fixed Bones", "Fit the given number of bones (--bones)"),
    ("MAX_ERROR", "Max Error", "The fewest bones whose RMS error is at most the bound (--max-error)"),
    ("MAX_DISTANCE", "Max Distance", "The fewest bones that move no vertex farther than the bound (--max-distance)"),
]
# the options the command line takes, with its defaults
_OPTIONS = (
    "budget",
    "bones",
    "bound",
    "max_bones",
    "skeleton",
    "keep_armature",
    "max_influences",
    "method",
    "smooth",
    "use_scene_range",
    "frame_start",
    "frame_end",
    "iterations",
    "lbfgs_iterations",
    "seed",
    "restarts",
)
# the error figures of skinfit's report kept on the converted objects
_FIGURES = ("erms", "disper", "max_avg_dist", "max", "rms", "erms_diag")


def _option_properties(skip_save):
    """Annotations for the conversion options (shared by the operator and the scene settings)."""
    opts = {"options": {"SKIP_SAVE"}} if skip_save else {}
    return {
        "budget": EnumProperty(name="Bones", items=_BUDGETS, default="BONES", **opts),
        "bones": IntProperty(
            name="Bones", description="Number of bones (--bones)", default=16, min=1, soft_max=200, **opts
        ),
        "bound": StringProperty(
            name="Bound",
            description="The error bound: 0.5mm, 2cm, a plain number (model units), "
            "or 0.1% / 1‰ of the rest pose's bounding-box diagonal",
            default="0.1%",
            **opts,
        ),
        "max_bones": IntProperty(
            name="Max Bones",
            description="The most bones the search may give the skeleton (--max-bones)",
            default=128,
            min=1,
            soft_max=256,
            **opts,
        ),
        "skeleton": BoolProperty(
            name="Skeleton",
            description="Find a joint hierarchy with fixed bone lengths over the fitted bones and "
            "re-fit under it (--skeleton)",
            default=False,
            **opts,
        ),
        "keep_armature": BoolProperty(
            name="Keep Armature",
            description="Keep the armature the mesh already has: its shape-key motion becomes new "
            "bones on it, and only the vertices the shape keys move get new weights (--keep-skeleton)",
            default=False,
            **opts,
        ),
        "max_influences": IntProperty(
            name="Influences",
            description="Bones per vertex (--max-influences); most engines read 4",
            default=4,
            min=1,
            max=8,
            **opts,
        ),
        "method": EnumProperty(name="Method", items=_METHODS, default="reduced", **opts),
        "smooth": FloatProperty(
            name="Smoothness",
            description="Laplacian weight smoothness over mesh neighbours (--smooth; linear method only)",
            default=0.0,
            min=0.0,
            soft_max=1.0,
            precision=4,
            **opts,
        ),
        "use_scene_range": BoolProperty(
            name="Scene Frame Range", description="Convert the scene's frame range", default=True, **opts
        ),
        "frame_start": IntProperty(
            name="Start", description="First frame (also the rest pose)", default=1, **opts
        ),
        "frame_end": IntProperty(name="End", description="Last frame", default=250, **opts),
        "iterations": IntProperty(
            name="Linear Iterations",
            description="Cap of the linear method (--iterations)",
            default=30,
            min=1,
            **opts,
        ),
        "lbfgs_iterations": IntProperty(
            name="L-BFGS Iterations",
            description="Cap of L-BFGS (--lbfgs-iterations)",
            default=300,
            min=1,
            **opts,
        ),
        "seed": IntProperty(name="Seed", description="Random seed (--seed)", default=0, min=0, **opts),
        "restarts": IntProperty(
            name="Restarts",
            description="Runs of the fit's start from different seeds, the best going on: less "
            "dependence on the seed, about one start's time each (--restarts)",
            default=1,
            min=1,
            max=32,
            **opts,
        ),
    }


class SkinfitPreferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    binary: StringProperty(
        name="skinfit Binary",
        description="Path of the skinfit executable (empty: 'skinfit' on PATH)",
        subtype="FILE_PATH",
        default="",
    )

    def draw(self, context):
        self.layout.prop(self, "binary")


class SkinfitSettings(bpy.types.PropertyGroup):
    """The sidebar's settings, used where the operator is run without them."""

    __annotations__ = _option_properties(skip_save=False)


def _draw_options(layout, data, scene):
    col = layout.column()
    col.prop(data, "budget", text="")
    if data.budget == "BONES":
        col.prop(data, "bones")
    else:
        col.prop(data, "bound")
        col.prop(data, "max_bones")
    col.prop(data, "keep_armature")
    if not data.keep_armature:  # the kept rig takes no new skeleton, method or smoothing
        col.prop(data, "skeleton")
    col.prop(data, "max_influences")
    if not data.keep_armature:
        col.prop(data, "method", text="")
        col.prop(data, "smooth")
    col.prop(data, "use_scene_range")
    if data.use_scene_range:
        col.label(text=f"Frames {scene.frame_start}–{scene.frame_end}")
    else:
        sub = col.column(align=True)
        sub.prop(data, "frame_start")
        sub.prop(data, "frame_end")
    col.separator()
    if not data.keep_armature:
        col.prop(data, "iterations")
        col.prop(data, "lbfgs_iterations")
    col.prop(data, "seed")
    if not data.keep_armature:  # the kept rig's joints are fitted without the pruning start
        col.prop(data, "restarts")


class SkinfitError(Exception):
    """A problem to report to the user as one line."""


class OBJECT_OT_skinfit_convert(bpy.types.Operator):
    """Convert the animation of the active mesh into an armature, weights and bone keys with skinfit"""

    bl_idname = "object.skinfit_convert"
    bl_label = "Convert to Skinned (skinfit)"
    # no REGISTER: a redo panel would re-run the conversion synchronously, freezing the UI
    bl_options = {"UNDO"}

    __annotations__ = dict(
        _option_properties(skip_save=True),
        dialog=BoolProperty(default=False, options={"HIDDEN", "SKIP_SAVE"}),
    )

    _timer = None
    _job = None

    @classmethod
    def poll(cls, context):
        if context.mode != "OBJECT":
            cls.poll_message_set("Switch to Object Mode")
            return False
        return True

    def draw(self, context):
        _draw_options(self.layout, self, context.scene)

    # -- entry points -------------------------------------------------------------------

    def invoke(self, context, event):
        self._fill_unset(context)
        if self.dialog:
            return context.window_manager.invoke_props_dialog(self, width=320)
        return self._start(context, modal=True)

    def execute(self, context):
        self._fill_unset(context)
        if self.dialog:
            # confirmed in the dialog: run in the background like a click in the sidebar
            values = {k: getattr(self, k) for k in _OPTIONS}
            result = bpy.ops.object.skinfit_convert("INVOKE_DEFAULT", **values)
            # the run that carries on (and makes the undo step) is that one
            return {"FINISHED"} if result == {"FINISHED"} else {"CANCELLED"}
        return self._start(context, modal=False)

    def modal(self, context, event):
        if event.type == "ESC":
            self._job.cancel()
            self._end_ui(context)
            self._cleanup()
            self.report({"WARNING"}, "skinfit: cancelled")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        if self._job.poll() is None:
            # 0–100: writing the frames, 100–1000: skinfit's iterations
            context.window_manager.progress_update(100 + int(900 * self._job.fraction()))
            _status(context, self._job.text())
            return {"PASS_THROUGH"}
        self._end_ui(context)
        return self._finish(context)

    def cancel(self, context):
        if self._job is not None:
            self._job.cancel()
        self._end_ui(context)
        self._cleanup()

    # -- the steps ----------------------------------------------------------------------

    def _fill_unset(self, context):
        settings = context.scene.skinfit
        for key in _OPTIONS:
            if not self.properties.is_property_set(key):
                setattr(self, key, getattr(settings, key))

    def _frames(self, scene):
        if self.use_scene_range:
            start, end = scene.frame_start, scene.frame_end
        else:
            start, end = self.frame_start, self.frame_end
        if end - start < 1:
            raise SkinfitError(
                f"the frame range {start}–{end} has {max(end - start + 1, 0)} frame(s): "
                "skinfit needs at least 2"
            )
        return start, list(range(start, end + 1))

    def _start(self, context, modal):
        """Checks, writes the frames, starts skinfit; synchronous unless `modal`."""
        self._tmp = None
        try:
            obj = context.active_object
            if obj is None:
                raise SkinfitError("no active object: select a mesh")
            if obj.type != "MESH":
                raise SkinfitError(f"'{obj.name}' is a {obj.type.lower()}, not a mesh")
            prefs = context.preferences.addons[__package__].preferences
            binary = runner.find_binary(bpy.path.abspath(prefs.binary) if prefs.binary else "")
            start, frames = self._frames(context.scene)
            self._object_name = obj.name
            self._start_frame = start
            scene = context.scene
            self._fps = scene.render.fps / scene.render.fps_base
            self._started = time.monotonic()

            wm = context.window_manager
            self._tmp = tempfile.mkdtemp(prefix="skinfit-blender-")
            paths = {
                k: os.path.join(self._tmp, f)
                for k, f in (
                    ("pc2", "frames.pc2"),
                    ("obj", "rest.obj"),
                    ("rigged", "rigged.glb"),
                    ("glb", "skinned.glb"),
                    ("report", "report.json"),
                )
            }
            self._paths = paths
            options = {k: getattr(self, k) for k in _OPTIONS}
            options["fps"] = self._fps
            wm.progress_begin(0, 1000)
            try:
                if self.keep_armature:
                    # the armature's animation and the motion before its modifier, as glTF
                    self._written = keep.write_input(context, obj, frames, self._fps, paths["rigged"])
                else:
                    positions, faces = export.sample_frames(
                        context,
                        obj,
                        frames,
                        lambda k, n: wm.progress_update(int(100 * k / n)),
                    )
            finally:
                if not modal:
                    wm.progress_end()
            if self.keep_armature:
                args = runner.keep_args(binary, paths["rigged"], paths["glb"], paths["report"], options)
            else:
                export.write_pc2(paths["pc2"], positions, float(start))
                export.write_obj(paths["obj"], positions[0], faces)
                args = runner.compress_args(
                    binary, paths["pc2"], paths["obj"], paths["glb"], paths["report"], options
                )
            self._job = runner.Job(args, options)
            self._exported = time.monotonic()
        except (SkinfitError, runner.BinaryError, export.ExportError) as e:
            return self._fail(context, str(e), modal)
        except Exception as e:  # never a traceback in the UI: one line, the details on the console
            traceback.print_exc()
            return self._fail(context, f"internal error: {e}", modal)

        if not modal:
            self._job.wait()
            for line in self._job.stdout:
                print(line)
            return self._finish(context)
        wm.progress_update(100)
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.modal_handler_add(self)
        _status(context, "skinfit: starting  (Esc to cancel)")
        return {"RUNNING_MODAL"}

    def _fail(self, context, message, modal):
        if modal:
            self._end_ui(context)
        self._cleanup()
        self.report({"ERROR"}, f"skinfit: {message}")
        return {"CANCELLED"}

    def _end_ui(self, context):
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        _status(context, None)

    def _cleanup(self):
        if getattr(self, "_tmp", None):
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    def _finish(self, context):
        """Reads skinfit's output and builds the rig (skinfit has exited)."""
        job, paths = self._job, self._paths
        self._job = None
        self._ran = time.monotonic()
        mesh = None
        try:
            missed = job.process.returncode == runner.TARGET_MISSED
            if job.process.returncode != 0 and not missed:
                raise SkinfitError(job.error_message())
            with open(paths["report"], encoding="utf-8") as f:
                report = json.load(f)
            skinned = glb.SkinnedMesh(glb.Glb.read(paths["glb"]))
            obj = bpy.data.objects.get(self._object_name)
            if obj is None:
                raise SkinfitError(f"'{self._object_name}' was removed while skinfit ran")
            if context.mode != "OBJECT":  # the user may have switched while skinfit ran
                bpy.ops.object.mode_set(mode="OBJECT")
            start, fps = self._start_frame, self._fps

            def frame_of(t):
                f = start + t * fps
                return float(round(f)) if abs(f - round(f)) < 1e-3 else f

            if self.keep_armature:
                arm, skinned_obj, _added = keep.apply(context, obj, skinned, self._written, frame_of)
            else:
                mesh = _rest_mesh(context, obj, self._start_frame)
                _check_rest(mesh, skinned)
                arm, skinned_obj, _action = rig.build(context, obj, mesh, skinned, frame_of, obj.name)
        except (SkinfitError, glb.GlbError, export.ExportError, OSError, ValueError, KeyError) as e:
            if mesh is not None:
                bpy.data.meshes.remove(mesh)
            self._cleanup()
            message = str(e) if isinstance(e, SkinfitError) else f"cannot read skinfit's output: {e}"
            self.report({"ERROR"}, f"skinfit: {message}")
            return {"CANCELLED"}
        except Exception as e:
            traceback.print_exc()
            if mesh is not None:
                bpy.data.meshes.remove(mesh)
            self._cleanup()
            self.report({"ERROR"}, f"skinfit: internal error: {e}")
            return {"CANCELLED"}
        self._cleanup()

        err = report["error"]
        now = time.monotonic()
        seconds = now - self._started
        steps = (
            f"writing the frames {self._exported - self._started:.1f} s, skinfit "
            f"{self._ran - self._exported:.1f} s, the rig {now - self._ran:.1f} s"
        )
        kept = report.get("keep_skeleton")
        # a kept armature is the user's: the figures go on the converted mesh only
        for target in (skinned_obj,) if kept else (skinned_obj, arm):
            for key in _FIGURES:
                target[f"skinfit_{key}"] = float(err[key])
            target["skinfit_bones"] = int(report["bones"])
            target["skinfit_skeleton"] = bool(self.skeleton) and not kept
            if kept:
                target["skinfit_added_bones"] = int(kept["added_joints"])
                target["skinfit_dropped_erms"] = float(kept["dropped_morphs_error"]["erms"])
            if report.get("search") is not None:
                target["skinfit_target"] = str(report["search"]["target"])
                target["skinfit_target_met"] = bool(report["search"]["met"])
            if missed:
                target["skinfit_warning"] = job.target_message()
            target["skinfit_frames"] = int(report["frames"])
            target["skinfit_seconds"] = round(seconds, 3)
            target["skinfit_source"] = obj.name
        obj.hide_set(True)
        obj.hide_render = True
        for o in context.view_layer.objects:
            o.select_set(False)
        skinned_obj.select_set(True)
        context.view_layer.objects.active = skinned_obj
        if missed:
            # the best file found is still imported; the user sees what it reached
            self.report({"WARNING"}, f"skinfit: {job.target_message()}")
        if kept:
            self.report(
                {"INFO"},
                f"skinfit: '{obj.name}' → {kept['added_joints']} new bones on '{arm.name}' over "
                f"{report['frames']} frames: ERMS {err['erms']:.4g} (without the shape keys "
                f"{kept['dropped_morphs_error']['erms']:.4g}), max {err['max']:.4g}, "
                f"RMS/diag {err['erms_diag']:.4g} ‰ ({seconds:.1f} s: {steps})",
            )
            return {"FINISHED"}
        self.report(
            {"INFO"},
            f"skinfit: '{obj.name}' → {report['bones']} bones over {report['frames']} frames: "
            f"ERMS {err['erms']:.4g}, DisPer {err['disper']:.4g} %, max {err['max']:.4g}, "
            f"RMS/diag {err['erms_diag']:.4g} ‰ ({seconds:.1f} s: {steps})",
        )
        return {"FINISHED"}


def _status(context, text):
    workspace = getattr(context, "workspace", None)
    if workspace is not None and hasattr(workspace, "status_text_set"):
        workspace.status_text_set(text)


def _rest_mesh(context, obj, frame):
    """A new mesh holding `obj`'s evaluated mesh at `frame` (UVs, materials kept)."""
    scene = context.scene
    current = scene.frame_current, scene.frame_subframe
    scene.frame_set(frame)
    try:
        depsgraph = context.evaluated_depsgraph_get()
        mesh = bpy.data.meshes.new_from_object(
            obj.evaluated_get(depsgraph), preserve_all_data_layers=True, depsgraph=depsgraph
        )
    finally:
        scene.frame_set(current[0], subframe=current[1])
    mesh.name = f"{obj.name}_skinned"
    return mesh


def _check_rest(mesh, skinned):
    """The output's vertices must be the rest mesh's, one for one."""
    if len(mesh.vertices) != len(skinned.rest):
        raise SkinfitError(
            f"skinfit's output has {len(skinned.rest)} vertices, the mesh {len(mesh.vertices)}"
        )
    worst = max(max(abs(a - b) for a, b in zip(v.co, p)) for v, p in zip(mesh.vertices, skinned.rest))
    if worst > 1e-4:
        raise SkinfitError(f"skinfit's rest pose differs from the mesh by {worst:.3g}")


class VIEW3D_PT_skinfit(bpy.types.Panel):
    bl_label = "skinfit"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "skinfit"

    def draw(self, context):
        layout = self.layout
        obj = context.active_object
        _draw_options(layout, context.scene.skinfit, context.scene)
        row = layout.row()
        row.scale_y = 1.4
        row.enabled = obj is not None and obj.type == "MESH"
        row.operator(OBJECT_OT_skinfit_convert.bl_idname, icon="ARMATURE_DATA")
        if obj is not None and "skinfit_erms" in obj:
            box = layout.box()
            box.label(text=f"From '{obj.get('skinfit_source', '')}'")
            rows = (
                ("Bones, frames", f"{obj['skinfit_bones']}, {obj['skinfit_frames']}"),
                ("ERMS", f"{obj['skinfit_erms']:.4g}"),
                ("DisPer", f"{obj['skinfit_disper']:.4g} %"),
                ("Max error", f"{obj['skinfit_max']:.4g}"),
                ("RMS / diagonal", f"{obj['skinfit_erms_diag']:.4g} ‰"),
            )
            if "skinfit_target" in obj:
                met = "met" if obj.get("skinfit_target_met") else "NOT met"
                rows += (("Target", f"{obj['skinfit_target']} {met}"),)
            if obj.get("skinfit_skeleton"):
                rows += (("Rig", "skeleton"),)
            if "skinfit_added_bones" in obj:
                rows += (
                    ("New bones", f"{obj['skinfit_added_bones']}"),
                    ("ERMS without them", f"{obj['skinfit_dropped_erms']:.4g}"),
                )
            for name, value in rows:
                split = box.split(factor=0.55)
                split.label(text=name)
                split.label(text=value)


def _menu(self, context):
    op = self.layout.operator(OBJECT_OT_skinfit_convert.bl_idname, icon="ARMATURE_DATA")
    op.dialog = True


_CLASSES = (SkinfitPreferences, SkinfitSettings, OBJECT_OT_skinfit_convert, VIEW3D_PT_skinfit)


def register():
    for cls in _CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.skinfit = bpy.props.PointerProperty(type=SkinfitSettings)
    bpy.types.VIEW3D_MT_object_animation.append(_menu)


def unregister():
    bpy.types.VIEW3D_MT_object_animation.remove(_menu)
    del bpy.types.Scene.skinfit
    for cls in reversed(_CLASSES):
        bpy.utils.unregister_class(cls)
