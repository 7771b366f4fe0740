#version 450
// Solves the IK of a chunk's clips: one clip per invocation, its frames in order, each
// warm-started from the previous frame's solution (and held within the velocity bound of it) and
// the first from the rest posture. Decodes the
// hand targets from the demo points; writes joints [points, dofs], error and status per point.
#extension GL_GOOGLE_include_directive : require
#include "layout.h"

layout(local_size_x_id = 0) in;
// The chain's DOF count and rotation axes (2 bits per DOF from bit 0), fixed per pipeline: loops
// over the DOFs unroll, the per-DOF arrays stay in registers and the axis branches fold away.
layout(constant_id = 1) const uint DOFS = 7u;
layout(constant_id = 2) const uint AXES = 0u;
// Orientation-aware (IkSettings::orientation_weight > 0): the 6-row solve, with bindings 8 to 10;
// false compiles the position-only solve, and those bindings are not read.
layout(constant_id = 3) const bool ORIENTED = false;
// With an elbow hint (chain.elbow_kind != 0): false compiles the solve without the hint's code.
layout(constant_id = 4) const bool HINTED = false;

layout(std430, set = 0, binding = 0) readonly buffer DemoPoints {
  vec4 demo_points[];
};
layout(std430, set = 0, binding = 1) readonly buffer Bases {
  mat4 bases[];
};
layout(std430, set = 0, binding = 2) readonly buffer Clips {
  ClipGpu clips[];
};
layout(std430, set = 0, binding = 3) readonly buffer Chain {
  IkChainGpu chain;
};
layout(std430, set = 0, binding = 4) writeonly buffer Joints {
  float joints[];
};
layout(std430, set = 0, binding = 5) writeonly buffer Errors {
  float errors[];
};
layout(std430, set = 0, binding = 6) writeonly buffer Statuses {
  uint statuses[];
};
layout(std430, set = 0, binding = 7) readonly buffer TargetFrames {
  TargetFrameGpu frames[];
};
// Per demo point its encoded hand orientation, and per target its frame's rotation (quaternions
// x, y, z, w: massreach::encode_orientation and frame_rotation); their product is the target.
layout(std430, set = 0, binding = 8) readonly buffer DemoOrientations {
  vec4 demo_orientations[];
};
layout(std430, set = 0, binding = 9) readonly buffer TargetRotations {
  vec4 target_rotations[];
};
layout(std430, set = 0, binding = 10) writeonly buffer OrientationErrors {
  float orientation_errors[];
};

layout(push_constant) uniform Push {
  IkPush push;
};

// The chain is read in every step; a private copy, loaded once per clip, lives in registers
// (on lavapipe each storage-buffer read is a per-lane loop).
IkChainGpu ik_chain;
#define IK_CHAIN ik_chain
#define IK_DOFS DOFS
#define IK_AXES AXES
#define IK_ORIENTED ORIENTED
#define IK_HINTED HINTED
#include "ik_solve.glsl"

// The hand targets are decoded here as retarget.comp does (the same float operations, so the same
// values as its hand output): one vec4 per frame from the small, cached demo points, where reading
// the hand output took three per-lane loads from memory on lavapipe.
#include "decode.glsl"

void main() {
  const uint group = gl_WorkGroupID.y * push.groups_x + gl_WorkGroupID.x;
  const uint clip = group * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
  if (clip >= push.clip_count || clip >= clips.length()) return;
  const ClipGpu c = clips[clip];
  if (c.target >= bases.length() || c.target >= frames.length()) return;
  const mat4 base = bases[c.target];
  const TargetFrameGpu frame = frames[c.target];
  // Bounds checks hoisted out of the loop: clamp the frame count to what every buffer holds.
  const uint points =
      min(uint(joints.length()) / DOFS, min(uint(errors.length()), uint(statuses.length())));
  const uint first = c.output_first_point;
  const uint demo_len = uint(demo_points.length());
  uint n = first < points ? min(c.frame_count, points - first) : 0u;
  n = c.demo_first_point < demo_len ? min(n, demo_len - c.demo_first_point) : 0u;
  vec4 target_rotation = vec4(0.0, 0.0, 0.0, 1.0);
  if (ORIENTED) {
    if (c.target >= target_rotations.length()) return;
    target_rotation = target_rotations[c.target];
    const uint orientation_len = uint(demo_orientations.length());
    n = c.demo_first_point < orientation_len ? min(n, orientation_len - c.demo_first_point) : 0u;
    n = first < uint(orientation_errors.length())
            ? min(n, uint(orientation_errors.length()) - first)
            : 0u;
  }

  ik_chain = chain;
  float q[DOFS];
  for (uint k = 0u; k < DOFS; ++k) q[k] = chain.dofs[k].limits_rest.z;
  vec3 columns[DOFS];
  vec3 effector = ik_start(q, columns);
  uint restart_budget = IK_RESTART_BUDGET;
  vec4 failed_target = vec4(0.0);
  for (uint f = 0u; f < n; ++f) {
    const uint p = first + f;
    const vec3 target = decode(frame, demo_points[c.demo_first_point + f].xyz);
    float error;
    uint iterations;
    const float step_time = f > 0u ? c.frame_time : 0.0;
    if (ORIENTED) {
      ik_target_orientation =
          normalize(ik_quat_mul(target_rotation, demo_orientations[c.demo_first_point + f]));
    }
    const uint status = solve_frame(q, columns, effector, target, base, step_time, restart_budget,
                                    failed_target, error, iterations);
    for (uint k = 0u; k < DOFS; ++k) joints[p * DOFS + k] = q[k];
    errors[p] = error;
    statuses[p] = status;
    if (ORIENTED) orientation_errors[p] = ik_orientation_error;
  }
}
