// Buffer and push-constant layouts shared by the host (C++) and the shaders (GLSL), declared once.
// std430 everywhere; no vec3 in arrays. The C++ side checks sizes and offsets with static_asserts.
#ifndef MASSREACH_LAYOUT_H
#define MASSREACH_LAYOUT_H

#ifdef __cplusplus
#include <cstddef>
#include <cstdint>
namespace massreach::gpu {
using uint = std::uint32_t;
struct alignas(16) vec4 {
  float x, y, z, w;
};
#endif

// A target's frame with the distance folded in: p = origin + axis_x*l.x + axis_y*l.y + axis_z*l.z.
struct TargetFrameGpu {
  vec4 origin;
  vec4 axis_x;
  vec4 axis_y;
  vec4 axis_z;
};

// One clip of a chunk: where its demo's encoded points start, how many frames, which target,
// and where its first output point goes (relative to the chunk).
struct ClipGpu {
  uint demo_first_point;
  uint frame_count;
  uint target;
  uint output_first_point;
};

struct RetargetPush {
  uint clip_count;
  uint groups_x;  // clip = gl_WorkGroupID.y * groups_x + gl_WorkGroupID.x
  uint pad0;
  uint pad1;
};

#ifdef __cplusplus
static_assert(sizeof(TargetFrameGpu) == 64 && offsetof(TargetFrameGpu, axis_z) == 48);
static_assert(sizeof(ClipGpu) == 16 && offsetof(ClipGpu, output_first_point) == 12);
static_assert(sizeof(RetargetPush) == 16);
}  // namespace massreach::gpu
#endif

#endif
