#version 450
// Decodes demo points into target frames: p = origin + X l.x + Y l.y + Z l.z, written as
// [points, 3] float, tightly packed, as hand.npy stores it.
//
// Shape, chosen for memory speed on lavapipe (llvmpipe 22.3), where every per-lane storage-buffer
// access is a loop over the subgroup's lanes and a load costs about twice a store:
// - Each subgroup takes `clips_per_group` consecutive clips. Clips of one demo share its points,
//   so a lane loads its demo points once and decodes them into every target of the run: per
//   point only the stores remain.
// - Lanes run over a clip's frames, GROUPS_PER_LANE groups of four points each: four points fill
//   exactly three vec4, so the body of a clip is written with 16-byte stores, adjacent lanes
//   writing adjacent 48 bytes. The three unaligned points at most at each end of a clip are
//   "extras", one per lane, stored as floats.
// - Where a four-point group starts depends on the clip's first output point modulo 4, which
//   repeats every fourth clip of a run (the clips of a demo are contiguous in the output, each
//   frame_count points long): the run is walked in four passes, one per residue of the clip index,
//   each with its own preloaded points.
// - A clip's table entry and target frame are read with one lane per word and handed to all
//   lanes by subgroupBroadcast, a register move: 3 loads instead of 20 per-lane ones.
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_ballot : require
#include "layout.h"

layout(local_size_x_id = 0) in;
// Four-point groups per lane per block of frames: a block is gl_SubgroupSize * 4 * GROUPS_PER_LANE
// frames, preloaded in registers.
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
layout(std430, set = 0, binding = 2) readonly buffer ClipWords {
  uint clip_words[];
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

// Whether the subgroup can share reads by broadcast: all of its lanes exist and at least one per
// word of a ClipGpu and eight per half TargetFrameGpu.
bool shares_reads() {
  return gl_SubgroupSize >= 8u && gl_WorkGroupSize.x % gl_SubgroupSize == 0u;
}

// A clip's target and first output point; target = ~0u when outside the table.
uvec2 clip_target_and_output(uint clip) {
  if (clip >= clips.length()) return uvec2(~0u, 0u);
  if (!shares_reads()) return uvec2(clips[clip].target, clips[clip].output_first_point);
  const uint word = clip_words[4u * clip + (gl_SubgroupInvocationID & 3u)];
  return uvec2(subgroupBroadcast(word, 2u), subgroupBroadcast(word, 3u));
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

// The clips [first, last) of one demo: `frame_count` points each from `demo_first`, the first
// clip's output starting at `output_first`.
void decode_run(uint first, uint last, uint demo_first, uint frame_count, uint output_first) {
  const uint lane = gl_SubgroupInvocationID;
  const uint lanes = gl_SubgroupSize;
  const uint out_points = uint(hand.length()) / 3u;
  for (uint residue = 0u; residue < 4u && first + residue < last; ++residue) {
    // Every clip of this pass starts at the same output position modulo 4.
    const uint phase = (output_first + residue * frame_count) & 3u;
    const uint head = min(frame_count, (4u - phase) & 3u);
    const uint groups = (frame_count - head) / 4u;
    const uint tail = head + 4u * groups;
    const uint extras = head + frame_count - tail;
    const uint block_groups = lanes * GROUPS_PER_LANE;
    for (uint block = 0u; block * block_groups < max(groups, 1u); ++block) {
      vec3 local[4u * GROUPS_PER_LANE];
      for (uint i = 0u; i < GROUPS_PER_LANE; ++i) {
        const uint g = block * block_groups + i * lanes + lane;
        for (uint k = 0u; k < 4u; ++k) {
          local[4u * i + k] =
              g < groups ? demo_points[demo_first + head + 4u * g + k].xyz : vec3(0.0);
        }
      }
      for (uint clip = first + residue; clip < last; clip += 4u) {
        const uvec2 to = clip_target_and_output(clip);
        // Bounds: a clip whose target or output lies outside the buffers, or that breaks the
        // layout (output not where the run puts it), is skipped whole.
        if (to.x >= frames.length() || to.y > out_points || frame_count > out_points - to.y ||
            (to.y & 3u) != phase) {
          continue;
        }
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
          const vec3 p0 = decode(f, local[4u * i]);
          const vec3 p1 = decode(f, local[4u * i + 1u]);
          const vec3 p2 = decode(f, local[4u * i + 2u]);
          const vec3 p3 = decode(f, local[4u * i + 3u]);
          const uint o = 3u * (to.y + head + 4u * g) / 4u;
          hand4[o] = vec4(p0, p1.x);
          hand4[o + 1u] = vec4(p1.yz, p2.xy);
          hand4[o + 2u] = vec4(p2.z, p3);
        }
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
        decode_run(begin, end, demo_first, frame_count, clips[begin].output_first_point);
      }
    }
    begin = end;
  }
}
