#version 450
// Decodes demo points into target frames: p = origin + X l.x + Y l.y + Z l.z, written as
// [points, 3] float, tightly packed, as hand.npy stores it.
//
// Shape, chosen for memory speed on lavapipe (llvmpipe 22.3), where every per-lane storage-buffer
// access is a loop over the subgroup's lanes, one scalar load or store per component, and a load
// costs about twice a store:
// - Each subgroup takes `clips_per_group` consecutive clips. Clips of one demo share its points,
//   so a lane loads its demo points once and decodes them into every target of the run: per
//   point only the stores remain.
// - Stores are 64-bit words (two floats each; the device needs shaderInt64): half as many
//   per-lane store iterations as floats would take. Four points fill exactly three 16-byte
//   u64vec2, adjacent lanes writing adjacent 48 bytes of four-point groups aligned in the output.
//   The three unaligned points at most at each end of a clip are "extras", one per lane, stored
//   as floats.
// - The clips are written in output order, one forward stream per subgroup (measured about 1.25x
//   faster than four passes over the run, one per output phase, which jumped between clips). Where
//   a clip's first group starts (its head, 0 to 3 points) depends on its output position modulo
//   4, so each lane keeps a window of seven points per group and takes the four from the head on.
// - A run's clips are consecutive targets written one after another, so only the run's first
//   table entry is read; a clip's target frame is read with one lane per word and handed to all
//   lanes by subgroupBroadcast, a register move: 2 loads instead of 16 per-lane ones.
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_ballot : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#include "layout.h"
#include "words.glsl"

layout(local_size_x_id = 0) in;
// Four-point groups per lane per block of frames: a block is gl_SubgroupSize * 4 * GROUPS_PER_LANE
// frames, preloaded in registers (seven points per group).
layout(constant_id = 1) const uint GROUPS_PER_LANE = 4u;

layout(std430, set = 0, binding = 0) readonly buffer DemoPoints {
  vec4 demo_points[];
};
layout(std430, set = 0, binding = 1) readonly buffer TargetFrames {
  TargetFrameGpu frames[];
};
layout(std430, set = 0, binding = 1) readonly buffer TargetFrameWords {
  float frame_words[];
};
layout(std430, set = 0, binding = 2) readonly buffer Clips {
  ClipGpu clips[];
};
layout(std430, set = 0, binding = 3) writeonly buffer Hand {
  float hand[];
};
layout(std430, set = 0, binding = 3) writeonly buffer Hand8 {
  u64vec2 hand8[];
};

layout(push_constant) uniform Push {
  RetargetPush push;
};

#include "decode.glsl"

// Whether the subgroup can share reads by broadcast: all of its lanes exist, at least eight (one
// per word of half a TargetFrameGpu).
bool shares_reads() {
  return gl_SubgroupSize >= 8u && gl_WorkGroupSize.x % gl_SubgroupSize == 0u;
}

TargetFrameGpu target_frame(uint target) {
  if (!shares_reads()) return frames[target];
  const uint lane = gl_SubgroupInvocationID & 7u;
  const float low = frame_words[16u * target + lane];
  const float high = frame_words[16u * target + 8u + lane];
  TargetFrameGpu f;
  f.origin =
      vec4(subgroupBroadcast(low, 0u), subgroupBroadcast(low, 1u), subgroupBroadcast(low, 2u), 0.0);
  f.axis_x =
      vec4(subgroupBroadcast(low, 4u), subgroupBroadcast(low, 5u), subgroupBroadcast(low, 6u), 0.0);
  f.axis_y = vec4(subgroupBroadcast(high, 0u), subgroupBroadcast(high, 1u),
                  subgroupBroadcast(high, 2u), 0.0);
  f.axis_z = vec4(subgroupBroadcast(high, 4u), subgroupBroadcast(high, 5u),
                  subgroupBroadcast(high, 6u), 0.0);
  return f;
}

// The clips [first, last) of one demo, targets from `first_target` on: `frame_count` points each
// from `demo_first`, the first clip's output starting at `output_first`, the others after it.
void decode_run(uint first, uint last, uint first_target, uint demo_first, uint frame_count,
                uint output_first) {
  const uint lane = gl_SubgroupInvocationID;
  // The subgroup's invocations: the last one of a work-group may be partly filled.
  const uint lanes = min(gl_SubgroupSize, gl_WorkGroupSize.x - gl_SubgroupID * gl_SubgroupSize);
  const uint out_points = uint(hand.length()) / 3u;
  const uint block_groups = lanes * GROUPS_PER_LANE;
  for (uint block = 0u; block * block_groups < max(frame_count / 4u, 1u); ++block) {
    // Group g's window: points 4g .. 4g + 6, of which a clip uses the four from its head on.
    vec3 window[7u * GROUPS_PER_LANE];
    for (uint i = 0u; i < GROUPS_PER_LANE; ++i) {
      const uint g = block * block_groups + i * lanes + lane;
      for (uint k = 0u; k < 7u; ++k) {
        window[7u * i + k] =
            4u * g + k < frame_count ? demo_points[demo_first + 4u * g + k].xyz : vec3(0.0);
      }
    }
    for (uint clip = first; clip < last; ++clip) {
      // The run's clips are consecutive targets with consecutive outputs: no table read.
      const uvec2 to =
          uvec2(first_target + clip - first, output_first + (clip - first) * frame_count);
      // Bounds: a clip whose target or output lies outside the buffers is skipped whole.
      if (to.x >= frames.length() || to.y > out_points || frame_count > out_points - to.y) {
        continue;
      }
      // Output groups of four points start at multiples of 4; the clip's first `head` points come
      // before its first group.
      const uint head = min(frame_count, (4u - (to.y & 3u)) & 3u);
      const uint groups = (frame_count - head) / 4u;
      const uint tail = head + 4u * groups;
      const uint extras = head + frame_count - tail;
      const TargetFrameGpu f = target_frame(to.x);
      // The head's and the tail's points (at most 3 each), in the first block.
      for (uint e = lane; block == 0u && e < extras; e += lanes) {
        const uint frame = e < head ? e : tail + e - head;
        const vec3 p = decode(f, demo_points[demo_first + frame].xyz);
        const uint o = 3u * (to.y + frame);
        hand[o] = p.x;
        hand[o + 1u] = p.y;
        hand[o + 2u] = p.z;
      }
      for (uint i = 0u; i < GROUPS_PER_LANE; ++i) {
        const uint g = block * block_groups + i * lanes + lane;
        if (g >= groups) continue;
        vec3 p[4];
        for (uint k = 0u; k < 4u; ++k) {
          const uint w = 7u * i + k;
          p[k] = decode(f, head == 0u   ? window[w]
                           : head == 1u ? window[w + 1u]
                           : head == 2u ? window[w + 2u]
                                        : window[w + 3u]);
        }
        const uint o = 3u * (to.y + head + 4u * g) / 4u;
        hand8[o] = u64vec2(pair(p[0].x, p[0].y), pair(p[0].z, p[1].x));
        hand8[o + 1u] = u64vec2(pair(p[1].y, p[1].z), pair(p[2].x, p[2].y));
        hand8[o + 2u] = u64vec2(pair(p[2].z, p[3].x), pair(p[3].y, p[3].z));
      }
    }
  }
}

void main() {
  // The work-group's clips, shared out among its subgroups.
  const uint group = gl_WorkGroupID.y * push.groups_x + gl_WorkGroupID.x;
  const uint group_first = group * push.clips_per_group;
  const uint group_last = min(group_first + push.clips_per_group, push.clip_count);
  const uint share = (push.clips_per_group + gl_NumSubgroups - 1u) / gl_NumSubgroups;
  const uint first = group_first + gl_SubgroupID * share;
  const uint last = min(first + share, group_last);
  // Runs of one demo: clip k of the chunk is target (first_target + k) % target_count.
  for (uint begin = first; begin < last;) {
    const uint left_in_demo = push.target_count - (push.first_target + begin) % push.target_count;
    const uint end = left_in_demo < last - begin ? begin + left_in_demo : last;
    if (begin < clips.length()) {
      const uint demo_first = clips[begin].demo_first_point;
      const uint frame_count = clips[begin].frame_count;
      const uint demo_len = uint(demo_points.length());
      if (frame_count > 0u && demo_first <= demo_len && frame_count <= demo_len - demo_first) {
        decode_run(begin, end, clips[begin].target, demo_first, frame_count,
                   clips[begin].output_first_point);
      }
    }
    begin = end;
  }
}
