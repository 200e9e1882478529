# Headless Blender: import one BVH or GLB file with Blender's own importer and write the world
# position of every bone's head on every frame, in the file's axes (Y up), as JSON:
#   blender -b --factory-startup --python tests/blender/joint_positions.py -- IN.bvh|IN.glb OUT.json [FPS]
# BVH files are read at global_scale 1 (file units), one file frame per scene frame; GLB files in
# metres, the scene at FPS (default 20) so that its keys land on whole frames. Used by
# crates/cli/tests/blender.rs, which compares the positions with the project's own reading.
import json
import sys

import builtins

import bpy

# Debian's Blender 3.4 BVH importer opens files with mode 'rU', which Python 3.11 removed
# ("ValueError: invalid mode: 'rU'"); 'U' only ever meant universal newlines, today's default.
_open = builtins.open
builtins.open = lambda file, mode="r", *a, **k: _open(file, mode.replace("U", ""), *a, **k)

args = sys.argv[sys.argv.index("--") + 1:]
src, out = args[0], args[1]
fps = int(args[2]) if len(args) > 2 else 20
bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene
scene.render.fps, scene.render.fps_base = fps, 1.0
if src.lower().endswith(".bvh"):
    bpy.ops.import_anim.bvh(filepath=src, global_scale=1.0, frame_start=0, use_fps_scale=False,
                            update_scene_fps=True, update_scene_duration=True, rotate_mode="NATIVE",
                            axis_forward="-Z", axis_up="Y")
else:
    # The same Blender's glTF importer still uses `np.bool`, which NumPy 1.24 removed.
    import numpy
    if "bool" not in numpy.__dict__:
        numpy.bool = bool
    bpy.ops.import_scene.gltf(filepath=src)
arm = next(o for o in scene.objects if o.type == "ARMATURE")
action = arm.animation_data.action if arm.animation_data else None
first, last = (int(action.frame_range[0]), int(action.frame_range[1])) if action else (0, 0)
frames = {}
for f in range(first, last + 1):
    scene.frame_set(f)
    for pb in arm.pose.bones:
        p = arm.matrix_world @ pb.head
        # Blender is Z up; the files are Y up: (x, y, z)_blender = (x, -z, y)_file.
        frames.setdefault(pb.name, []).append([p.x, p.z, -p.y])
json.dump({"fps": scene.render.fps / scene.render.fps_base, "first": first, "last": last, "bones": frames}, open(out, "w"))
print(f"joint_positions: {len(frames)} bones, frames {first}..{last} -> {out}")
