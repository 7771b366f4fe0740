#version 450
// Decodes demo points into target frames: p = origin + X l.x + Y l.y + Z l.z.
// Each work-group takes `clips_per_group` consecutive clips (fewer, longer work-groups: on CPU
// devices every work-group has a fixed launch cost), its invocations stride over each clip's
// frames. Output is [points, 3] float, tightly packed, as hand.npy stores it; four points fill
// exactly three vec4, so the body of every clip is written with 16-byte stores and only the
// unaligned head and tail point by point.
#extension GL_GOOGLE_include_directive : require
#include "layout.h"

layout(local_size_x_id = 0) in;

layout(std430, set = 0, binding = 0) readonly buffer DemoPoints {
  vec4 demo_points[];
};
layout(std430, set = 0, binding = 1) readonly buffer TargetFrames {
  TargetFrameGpu frames[];
};
layout(std430, set = 0, binding = 2) readonly buffer Clips {
  ClipGpu clips[];
};
layout(std430, set = 0, binding = 3) writeonly buffer Hand {
  float hand[];
};
layout(std430, set = 0, binding = 3) writeonly buffer Hand4 {
  vec4 hand4[];
};

layout(push_constant) uniform Push {
  RetargetPush push;
};

#include "decode.glsl"

void store_point(uint point, vec3 p) {
  const uint o = 3u * point;
  hand[o] = p.x;
  hand[o + 1u] = p.y;
  hand[o + 2u] = p.z;
}

void decode_clip(ClipGpu c) {
  if (c.target >= frames.length()) return;
  const TargetFrameGpu f = frames[c.target];
  // Bounds checks hoisted out of the loops: clamp the frame count to what both buffers hold.
  const uint demo_len = uint(demo_points.length());
  const uint out_len = uint(hand.length()) / 3u;
  uint n = c.frame_count;
  n = c.demo_first_point < demo_len ? min(n, demo_len - c.demo_first_point) : 0u;
  n = c.output_first_point < out_len ? min(n, out_len - c.output_first_point) : 0u;
  // Points before the first output point that starts a vec4 (a multiple of four), and whole
  // groups of four after it.
  const uint head = min(n, (4u - (c.output_first_point & 3u)) & 3u);
  const uint groups = (n - head) / 4u;
  const uint tail = head + 4u * groups;
  const uint lane = gl_LocalInvocationID.x;
  if (lane < head) {
    store_point(c.output_first_point + lane, decode(f, demo_points[c.demo_first_point + lane].xyz));
  }
  if (lane < n - tail) {
    const uint i = tail + lane;
    store_point(c.output_first_point + i, decode(f, demo_points[c.demo_first_point + i].xyz));
  }
  for (uint g = lane; g < groups; g += gl_WorkGroupSize.x) {
    const uint i = head + 4u * g;
    const uint src = c.demo_first_point + i;
    const vec3 p0 = decode(f, demo_points[src].xyz);
    const vec3 p1 = decode(f, demo_points[src + 1u].xyz);
    const vec3 p2 = decode(f, demo_points[src + 2u].xyz);
    const vec3 p3 = decode(f, demo_points[src + 3u].xyz);
    const uint o = 3u * (c.output_first_point + i) / 4u;
    hand4[o] = vec4(p0, p1.x);
    hand4[o + 1u] = vec4(p1.yz, p2.xy);
    hand4[o + 2u] = vec4(p2.z, p3);
  }
}

void main() {
  const uint group = gl_WorkGroupID.y * push.groups_x + gl_WorkGroupID.x;
  const uint first = group * push.clips_per_group;
  const uint last = min(min(first + push.clips_per_group, push.clip_count), uint(clips.length()));
  for (uint clip = first; clip < last; ++clip) decode_clip(clips[clip]);
}
