#version 450
// Decodes demo points into target frames: one work-group per clip, its invocations stride over
// the clip's frames. Output is [points, 3] float, tightly packed, as hand.npy stores it.
#extension GL_GOOGLE_include_directive : require
#include "layout.h"

layout(local_size_x_id = 0) in;

layout(std430, set = 0, binding = 0) readonly buffer DemoPoints { vec4 demo_points[]; };
layout(std430, set = 0, binding = 1) readonly buffer TargetFrames { TargetFrameGpu frames[]; };
layout(std430, set = 0, binding = 2) readonly buffer Clips { ClipGpu clips[]; };
layout(std430, set = 0, binding = 3) writeonly buffer Hand { float hand[]; };

layout(push_constant) uniform Push { RetargetPush push; };

void main() {
  const uint clip = gl_WorkGroupID.y * push.groups_x + gl_WorkGroupID.x;
  if (clip >= push.clip_count || clip >= clips.length()) return;
  const ClipGpu c = clips[clip];
  if (c.target >= frames.length()) return;
  const TargetFrameGpu f = frames[c.target];
  // Bounds checks hoisted out of the loop: clamp the frame count to what both buffers hold.
  const uint demo_len = uint(demo_points.length());
  const uint out_len = uint(hand.length()) / 3u;
  uint n = c.frame_count;
  n = c.demo_first_point < demo_len ? min(n, demo_len - c.demo_first_point) : 0u;
  n = c.output_first_point < out_len ? min(n, out_len - c.output_first_point) : 0u;
  for (uint i = gl_LocalInvocationID.x; i < n; i += gl_WorkGroupSize.x) {
    const vec3 l = demo_points[c.demo_first_point + i].xyz;
    const vec3 p = f.origin.xyz + f.axis_x.xyz * l.x + f.axis_y.xyz * l.y + f.axis_z.xyz * l.z;
    const uint o = 3u * (c.output_first_point + i);
    hand[o] = p.x;
    hand[o + 1u] = p.y;
    hand[o + 2u] = p.z;
  }
}
