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
// where its first output point goes (relative to the chunk), and its seconds per frame (the IK's
// velocity bound).
struct ClipGpu {
  uint demo_first_point;
  uint frame_count;
  uint target;
  uint output_first_point;
  float frame_time;
  uint pad0;
  uint pad1;
  uint pad2;
};

struct RetargetPush {
  uint clip_count;
  uint groups_x;         // group = gl_WorkGroupID.y * groups_x + gl_WorkGroupID.x
  uint clips_per_group;  // the group's clips: [group * clips_per_group, + clips_per_group)
  uint target_count;     // the job's targets: a demo's clips are runs of this many
  uint first_target;     // target of the chunk's first clip
  uint pad0;
  uint pad1;
  uint pad2;
};

// ik.comp: the lanes take the chunk's clips from a queue (IkQueueGpu), so the dispatch's size
// only has to be at least clip_count invocations. A clip still solving once its subgroup's loop
// passes reach suspend_after is suspended at its next frame (its state in IkResumeGpu, its
// position in the list at suspended_first) and a later dispatch of the chunk resumes it.
struct IkPush {
  uint clip_count;       // the queue's length
  uint take_below;       // lanes take clips while their subgroup's loop passes are below this
  uint suspend_after;    // and suspend them at their next frame from this many on
  uint resumed_first;    // MASSREACH_IK_FRESH_CLIPS: the queue is the clip table; else its
                         // positions in the clip table are the list entries from here on
  uint suspended_first;  // where the list of the clips suspended in this dispatch starts
  uint bounded_seeds;    // 1: a frame within the velocity bound restarts from the seeds too
                         // (repairs 0); 0: from the rest posture alone
  uint pad0;
  uint pad1;
};

#define MASSREACH_IK_FRESH_CLIPS 0xffffffffu

// ik.comp's queue of the chunk's clips; zero before each dispatch.
struct IkQueueGpu {
  uint next_clip;        // the next entry of the queue to take
  uint finished_clips;   // clips whose frames are all written
  uint suspended_clips;  // clips suspended, to be resumed by the next dispatch
  uint iterations;       // the descents' iterations, every start's (FrameSolve::iterations')
};

// A suspended clip's state (per position in the clip table): the frame to solve next and what
// else the clip carries between frames (ClipState in ik_solver.hpp); its posture is its last
// written frame's joints.
struct IkResumeGpu {
  vec4 failed_target;  // xyz: the last frame whose restarts all failed; w: 1 if there is one
  uint next_frame;
  uint restart_budget;
  float warm_lambda;  // the lambda the next frame's warm start begins at (ClipState::warm_lambda)
  uint pad;
};

#define MASSREACH_MAX_CHAIN_DOFS 16

// One DOF of an IK chain (ChainDof): translate by the offset, then rotate about the local axis.
struct ChainDofGpu {
  vec4 offset_axis;  // xyz: offset, metres; w: axis, 0 = X, 1 = Y, 2 = Z (exact in float)
  vec4 limits_rest;  // x: lower, y: upper, z: rest (radians); w: max_velocity (radians/s)
};

// An IK chain and its settings (ChainModel, IkSettings), read by shaders/ik_solve.glsl.
struct IkChainGpu {
  ChainDofGpu dofs[MASSREACH_MAX_CHAIN_DOFS];
  vec4 effector_offset;  // xyz: from the last DOF's frame; w: unused
  uint dof_count;
  uint max_iterations;
  float tolerance;           // metres
  float null_space_gain;     // per iteration
  float max_step;            // radians per iteration and DOF
  float reach;               // chain_reach(): link lengths after the first joint, effector included
  uint elbow_kind;           // ElbowHint::Kind: 0 none, 1 direction, 2 point
  uint elbow_dof;            // the chain's first DOF of the elbow joint
  vec4 elbow_hint;           // xyz: the hint's direction or point, base frame; w: its weight
  float orientation_weight;  // metres per radian; read only by orientation-aware pipelines
  float orientation_tolerance;  // radians
  uint pad0;
  uint pad1;
};

#ifdef __cplusplus
static_assert(sizeof(ChainDofGpu) == 32 && offsetof(ChainDofGpu, limits_rest) == 16);
static_assert(sizeof(IkChainGpu) == 592 && offsetof(IkChainGpu, effector_offset) == 512 &&
              offsetof(IkChainGpu, dof_count) == 528 && offsetof(IkChainGpu, reach) == 548 &&
              offsetof(IkChainGpu, elbow_hint) == 560 &&
              offsetof(IkChainGpu, orientation_tolerance) == 580);
static_assert(sizeof(TargetFrameGpu) == 64 && offsetof(TargetFrameGpu, axis_z) == 48);
static_assert(sizeof(ClipGpu) == 32 && offsetof(ClipGpu, frame_time) == 16);
static_assert(sizeof(RetargetPush) == 32 && sizeof(IkPush) == 32 && sizeof(IkQueueGpu) == 16 &&
              sizeof(IkResumeGpu) == 32);
}  // namespace massreach::gpu
#endif

#endif
