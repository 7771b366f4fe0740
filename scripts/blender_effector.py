# What Blender makes of BVH clips: imports each file with Blender's own BVH importer and writes the
# world position of one joint per frame, as JSON, for tests/test_blender.cpp to compare.
#
#   blender -b --factory-startup --python scripts/blender_effector.py -- OUT.json \
#       FILE.bvh JOINT [FILE.bvh JOINT ...]
#
# JOINT is a massreach joint name: a joint gives its bone's head, an end site ("PARENT_end") the
# tail of its parent's bone, which Blender's importer puts on the end site.
import builtins
import json
import sys

import bpy
from io_anim_bvh import import_bvh
from mathutils import Matrix

# Blender's bug, not ours: Blender 3.4's importer opens the file with mode 'rU', which Python 3.11
# no longer accepts. Its module-level open() is replaced by one that drops the 'U'.
import_bvh.open = lambda path, mode="r", *args, **kwargs: builtins.open(
    path, mode.replace("U", ""), *args, **kwargs
)


def effector_track(path, joint):
    before = set(bpy.data.objects)
    # The identity global matrix keeps the file's axes (Y up) and units: no conversion to
    # Blender's Z up, so positions compare directly with massreach's.
    import_bvh.load(bpy.context, path, global_matrix=Matrix.Identity(4), frame_start=1)
    (armature,) = [o for o in bpy.data.objects if o not in before and o.type == "ARMATURE"]
    scene = bpy.context.scene
    frames = int(armature.animation_data.action.frame_range[1])
    bone, end = joint, "head"
    if joint not in armature.pose.bones and joint.endswith("_end"):
        bone, end = joint[: -len("_end")], "tail"
    track = []
    for frame in range(1, frames + 1):
        scene.frame_set(frame)
        pose_bone = armature.evaluated_get(bpy.context.evaluated_depsgraph_get()).pose.bones[bone]
        track.append(list(armature.matrix_world @ getattr(pose_bone, end)))
    bpy.data.objects.remove(armature)
    return track


def main():
    args = sys.argv[sys.argv.index("--") + 1 :]
    out, pairs = args[0], args[1:]
    files = [
        {"path": path, "joint": joint, "positions": effector_track(path, joint)}
        for path, joint in zip(pairs[0::2], pairs[1::2])
    ]
    with open(out, "w") as f:
        json.dump({"blender": bpy.app.version_string, "files": files}, f)


try:
    main()
except Exception:
    import traceback

    traceback.print_exc()
    sys.exit(1)
