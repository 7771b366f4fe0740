#version 450
// Solves the IK of a chunk's clips: each lane takes clips from the chunk's queue, one at a time,
// and solves its frames in order, each warm-started from the previous frame's solution (and held
// within the velocity bound of it) and the first from the rest posture, one step at a time per
// lane (solve_queue), position-only or orientation-aware (ORIENTED). Decodes the hand targets
// from the demo points; writes joints [points, dofs], error and status per point. In the
// SUSPENDABLE variant a clip whose subgroup nears lavapipe's loop limit is suspended between two
// frames and resumed by a later dispatch (RESUMING), with the same results (IkPush).
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#extension GL_KHR_shader_subgroup_ballot : require
#extension GL_KHR_shader_subgroup_vote : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#include "layout.h"
#include "words.glsl"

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
// Clips may be suspended (IkPush::suspend_after), and the dispatch resumes suspended ones
// (IkPush::resumed_first). false compiles the kernel without that code, which lavapipe would run
// on every pass whether a lane needs it or not (and counts loop passes only roughly); the host
// checks that every clip finished and, where lavapipe's loop limit cut one short, solves the
// chunk again with suspension.
layout(constant_id = 5) const bool SUSPENDABLE = false;
layout(constant_id = 6) const bool RESUMING = false;
// The DOFs whose offsets are not zero (bit k for DOF k), fixed per pipeline with the axes: the FK
// skips the others' translations (the 7-DOF arm's joints of 3, 2 and 2 DOFs each share a
// point). Measured with bench_ik, per CPU second: hard 1.04x, friendly-orientation 1.03x, friendly
// 1.00x (3 pairs). The float results change by rounding alone.
layout(constant_id = 7) const uint OFFSETS = 0xffffffffu;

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
layout(std430, set = 0, binding = 4) writeonly buffer JointWords {
  uint64_t joint_words[];
};
layout(std430, set = 0, binding = 4) writeonly buffer JointBlocks {
  u64vec2 joint_blocks[];
};
// A resumed clip's posture: the joints of its last written frame.
layout(std430, set = 0, binding = 4) readonly buffer WrittenJoints {
  float written_joints[];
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

// The chunk's queue of clips (positions in the clip table, taken in order) and the count of
// clips solved, which the host checks.
layout(std430, set = 0, binding = 11) coherent buffer Queue {
  IkQueueGpu queue;
};

// Suspended clips: their state by clip table position, and the lists of their positions (the
// dispatch resuming them reads one, and writes the clips it suspends in turn to another).
layout(std430, set = 0, binding = 12) buffer Resumes {
  IkResumeGpu resumes[];
};
layout(std430, set = 0, binding = 13) buffer SuspendedLists {
  uint suspended_positions[];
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
#define IK_OFFSETS OFFSETS
#define IK_HINTED HINTED
#include "ik_solve.glsl"

// The hand targets are decoded here as retarget.comp does (the same float operations, so the same
// values as its hand output): one vec4 per frame from the small, cached demo points, where reading
// the hand output took three per-lane loads from memory on lavapipe.
#include "decode.glsl"

// The row's joint at offset a0, a1, a2 or a3 as r is 0 to 3, each offset a constant once inlined:
// three selects, not an indexed private array. (Scalars: SPIRV-Tools' folding of specialization
// constant vectors, which the validation layer runs, writes invalid SPIR-V.)
float joint_at(float q[DOFS], uint r, uint a0, uint a1, uint a2, uint a3) {
  const uint last = DOFS - 1u;
  return r == 0u   ? q[min(a0, last)]
         : r == 1u ? q[min(a1, last)]
         : r == 2u ? q[min(a2, last)]
                   : q[min(a3, last)];
}

// Point p's joints in as few store loops as the row's alignment allows (words.glsl). Where
// DOFS % 4 == 3 (the 7-DOF arm), every row is one float, one 64-bit word and DOFS / 4 16-byte
// blocks of two words, in the order where it starts, r floats past 16 bytes, sets: r = 0 blocks,
// word, float; 1 float, word, blocks; 2 word, blocks, float; 3 float, blocks, word. Otherwise the
// 8-byte aligned pairs are words and an odd count's one float is left over at whichever end.
// Measured for the 7-DOF arm with bench_ik, per CPU second: 4 loops (float and words) against 7
// floats, friendly 1.03x, friendly-orientation 1.15x, hard 1.00x; 3 loops (the blocks) against 4,
// friendly 1.00-1.04x, friendly-orientation 0.97-1.00x, hard 1.01-1.02x.
void store_joints(uint p, float q[DOFS]) {
  const uint first = p * DOFS;
  if (DOFS % 4u == 3u) {
    const uint r = first & 3u;
    const uint last = DOFS - 1u;
    const uint float_at = (r & 1u) == 0u ? last : 0u;
    const uint word_at = r == 0u ? last - 2u : r == 1u ? 1u : r == 2u ? 0u : last - 1u;
    const uint block_at = (4u - r) & 3u;
    joints[first + float_at] = joint_at(q, r, last, 0u, last, 0u);
    joint_words[(first + word_at) / 2u] =
        pair(joint_at(q, r, last - 2u, 1u, 0u, last - 1u), joint_at(q, r, last - 1u, 2u, 1u, last));
    for (uint j = 0u; j < DOFS / 4u; ++j) {
      float v[4];
      for (uint i = 0u; i < 4u; ++i) {
        const uint k = 4u * j + i;
        v[i] = joint_at(q, r, k, k + 3u, k + 2u, k + 1u);
      }
      joint_blocks[(first + block_at) / 4u + j] = u64vec2(pair(v[0], v[1]), pair(v[2], v[3]));
    }
    return;
  }
  const uint odd = first & 1u;  // 0 where DOFS is even
  for (uint j = 0u; j < DOFS / 2u; ++j) {
    const uint k = 2u * j;
    joint_words[(first + odd) / 2u + j] =
        odd == 0u ? pair(q[k], q[k + 1u])
                  : pair(q[min(k + 1u, DOFS - 1u)], q[min(k + 2u, DOFS - 1u)]);
  }
  if (DOFS % 2u == 1u) {
    joints[odd == 0u ? first + DOFS - 1u : first] = odd == 0u ? q[DOFS - 1u] : q[0];
  }
}

// A lane's mode between the steps of solve_queue: each step does one FK, of the posture the mode
// asks for; the phase between the steps finishes and sets up frames.
const uint DESCEND = 0u;    // the start's descent goes on: the step evaluates its trial
const uint RESTART = 1u;    // the step evaluates start `start`
const uint RESTORE = 2u;    // the step evaluates best (no later start found a better posture)
const uint FINISH = 3u;     // the frame is solved: the next phase writes it and sets up the next
const uint SETUP = 4u;      // the phase sets up frame f (the clip's first, or after an FINISH)
const uint DONE = 5u;       // the clip's frames are all written (or the lane holds none yet)
const uint SUSPENDED = 6u;  // the clip stops before frame f, for a later dispatch to resume

// The end of a start whose descent is over, at error err (converged: within the tolerances):
// keep it if best, then the next start (the rest posture, then the seeds: only while retry,
// the clip's restart budget lasts, no start converged and fewer than `starts` ran: with repairs,
// a frame within the velocity bound runs no seeds), or the frame's end, restoring the best posture
// if a later start left q elsewhere. Each restart takes max_iterations from the budget, whatever
// it used.
void end_start(float err, bool converged, float q[DOFS], bool retry, bool first_frame, uint starts,
               inout uint start, inout uint restart_budget, inout float best[DOFS],
               inout float best_err, inout bool best_converged, inout bool last_is_best,
               out uint mode) {
  if (start > 0u) restart_budget -= min(restart_budget, IK_CHAIN.max_iterations);
  last_is_best = start == 0u || err < best_err * (1.0 - IK_TIE_RELATIVE);
  if (last_is_best) {
    best_err = err;
    best_converged = converged;
    for (uint k = 0u; k < DOFS; ++k) best[k] = q[k];
  }
  ++start;
  bool again = !best_converged && start < starts && retry && restart_budget != 0u;
  // On a clip's first frame start 0 began at the rest posture within the limits, where start 1
  // would repeat its descent exactly and lose the tie: charged as run, not run (as search() in
  // ik_solver.hpp skips it wherever a warm start lies there; elsewhere it changes nothing but the
  // work, so the kernel tests only the case that needs no comparison).
  if (again && first_frame && start == 1u) {
    restart_budget -= min(restart_budget, IK_CHAIN.max_iterations);
    last_is_best = false;
    ++start;
    again = restart_budget != 0u;  // start 2 is a seed; the other conditions still hold
  }
  mode = again ? RESTART : (last_is_best ? FINISH : RESTORE);
}

// A lane's clip, as the clip table gives it, with the frame count clamped to what every buffer
// holds (0: nothing to solve or write).
struct LaneClip {
  uint position;  // in the clip table
  ClipGpu c;
  mat4 base;
  TargetFrameGpu frame;
  vec4 target_rotation;
  uint first;
  uint n;
};

LaneClip load_clip(uint index) {
  LaneClip lane;
  lane.position = index;
  lane.c = clips[min(index, uint(clips.length()) - 1u)];
  lane.first = lane.c.output_first_point;
  lane.target_rotation = vec4(0.0, 0.0, 0.0, 1.0);
  const bool known = index < uint(clips.length()) && lane.c.target < bases.length() &&
                     lane.c.target < frames.length() &&
                     (!ORIENTED || lane.c.target < target_rotations.length());
  const uint target = known ? lane.c.target : 0u;
  lane.base = bases[target];
  lane.frame = frames[target];
  if (ORIENTED) lane.target_rotation = target_rotations[target];
  // Bounds checks hoisted out of the loops: clamp the frame count to what every buffer holds.
  const uint points =
      min(uint(joints.length()) / DOFS, min(uint(errors.length()), uint(statuses.length())));
  const uint demo_len = uint(demo_points.length());
  uint n = lane.first < points ? min(lane.c.frame_count, points - lane.first) : 0u;
  n = lane.c.demo_first_point < demo_len ? min(n, demo_len - lane.c.demo_first_point) : 0u;
  if (ORIENTED) {
    const uint orientation_len = uint(demo_orientations.length());
    n = lane.c.demo_first_point < orientation_len
            ? min(n, orientation_len - lane.c.demo_first_point)
            : 0u;
    n = lane.first < uint(orientation_errors.length())
            ? min(n, uint(orientation_errors.length()) - lane.first)
            : 0u;
  }
  lane.n = known ? n : 0u;
  return lane;
}

// The next `count` positions of the chunk's queue for the subgroup's lanes that ask (one atomic
// per subgroup); each lane's own is first + its rank among them.
uint take_from_queue(uint count) {
  uint first = 0u;
  if (count > 0u && subgroupElect()) first = atomicAdd(queue.next_clip, count);
  return subgroupBroadcastFirst(first);
}

// The frames, starts and operations of massreach::detail::solve per clip (same float results),
// stepped one FK at a time per lane, each lane on its own frame of its own clip (see the steps
// loop). A frame loop around the descent made every frame cost a subgroup its slowest lane's
// iterations. Measured with bench_ik against that frame loop (frame-solves/s, lavapipe):
// orientation-aware, where the 6-row solve takes ~20 iterations per frame and they vary far more
// between the lanes (lane efficiency 0.30 frame by frame, 0.64 step at a time), about 1.9x;
// position-only, the hard job 1.44x and the friendly one 0.89x per CPU second (its frames take
// ~1.5 iterations and its lanes as many: a trip's bookkeeping costs more than the stepping gains
// there). A lane whose clip is done takes the chunk's next one from the queue, so a subgroup no
// longer runs as long as its slowest clip with the other lanes idle.
void solve_queue() {
  const float lambda_min = IK_LAMBDA_MIN * ik_chain.reach;
  const float lambda_max = IK_LAMBDA_MAX * ik_chain.reach;

  // The lane's clip.
  LaneClip lane;
  mat3 base_rotation_t = mat3(1.0);
  // The lane's posture: q (always within the limits), its FK (columns, axes, rotation, effector)
  // and its residual for the current frame.
  float q[DOFS];
  vec3 columns[DOFS];
  vec3 axes[DOFS];
  mat3 rotation;
  vec3 effector;
  IkPoseResidual residual;
  // What the clip carries from frame to frame (ClipState in ik_solver.hpp): its restarts' state
  // and, position-only, the lambda the next frame's warm start begins at.
  uint restart_budget = IK_RESTART_BUDGET;
  vec4 failed_target = vec4(0.0);
  float warm_lambda = lambda_min;
  // The current frame f: its target, the box the velocity bound leaves, its start and best.
  uint f = 0u;
  vec3 target = vec3(0.0);
  vec3 goal = vec3(0.0);
  vec3 aim = vec3(0.0);
  bool beyond = false;
  bool retry = false;
  uint starts = 2u;  // the frame's (set at its setup): with repairs, 2 within the velocity bound
  mat3 goal_rotation = mat3(1.0);
  float lower[DOFS];
  float upper[DOFS];
  float anchor[DOFS];
  uint start = 0u;
  float best[DOFS];
  float best_err = 0.0;
  bool best_converged = false;
  bool last_is_best = true;
  // The current start's descent.
  float lambda = lambda_min;
  uint step = 0u;
  bool stalled = false;
  float checkpoint = 0.0;  // a restart's, for ik_stagnant

  // The subgroup's loop passes so far, all loops counted (lavapipe ends every loop of an
  // invocation after 65535 in all): each lane counts the passes of the loops it is in, evened
  // out by subgroupMax after the clip loop and, SUSPENDABLE, after each loop that lanes leave at
  // different passes (the freeze loop in every step, the steps loop once per phase: an exact
  // count); without, each step counts the freeze loop at its bound (DOFS + 1). Lanes take clips
  // only while this is below push.take_below and, SUSPENDABLE, suspend their clips at the next
  // frame from push.suspend_after on (host side: below 65535 by one frame's worst case).
  uint passes = 0u;
  uint iterations = 0u;  // this lane's descent iterations, added to the queue's count at the end
  bool holds_clip = false;
  uint mode = DONE;
  bool queue_open = true;
  for (;;) {
    ++passes;
    // Lanes whose clip is done (or that hold none yet) take the queue's next clips; a lane whose
    // clip is suspended takes none (the queue is closed by then) and stores its state at the end.
    if (mode >= DONE && holds_clip) holds_clip = false;
    queue_open = queue_open && passes < push.take_below;
    const bool wants = mode == DONE && queue_open;
    const uvec4 asking = subgroupBallot(wants);
    const uint first_taken = take_from_queue(subgroupBallotBitCount(asking));
    if (wants) {
      const uint entry = first_taken + subgroupBallotExclusiveBitCount(asking);
      holds_clip = entry < push.clip_count;
      if (holds_clip) {
        lane = load_clip(RESUMING ? suspended_positions[push.resumed_first + entry] : entry);
        base_rotation_t = transpose(mat3(lane.base));
        if (RESUMING) {
          // Where the clip was suspended: the state after its frame next_frame - 1.
          const IkResumeGpu state = resumes[lane.position];
          f = min(state.next_frame, lane.n);
          restart_budget = state.restart_budget;
          failed_target = state.failed_target;
          warm_lambda = state.warm_lambda;
          const uint written = (lane.first + max(f, 1u) - 1u) * DOFS;
          for (uint k = 0u; k < DOFS; ++k) q[k] = written_joints[written + k];
        } else {
          // The clip starts at the rest posture (start 1, within the joint limits). (Its FK kept
          // from the start costs the kernel more in the registers it holds than one FK per clip.)
          for (uint k = 0u; k < DOFS; ++k) {
            const vec4 lr = ik_chain.dofs[k].limits_rest;
            q[k] = ik_start_value(1u, k, lr.x, lr.y);
          }
          restart_budget = IK_RESTART_BUDGET;
          failed_target = vec4(0.0);
          warm_lambda = lambda_min;
          f = 0u;
        }
        effector = ik_forward_pose(q, columns, axes, rotation);
        mode = f < lane.n ? SETUP : DONE;
        if (mode == DONE) atomicAdd(queue.finished_clips, 1u);
      }
    }
    // The queue's end passes no clip to any lane that asks: once one has none, none comes later.
    queue_open = queue_open && subgroupAll(!wants || holds_clip);
    if (!holds_clip) break;

    const uint clip_lanes = subgroupBallotBitCount(subgroupBallot(mode < DONE));
    // Inside an `if`: lavapipe reads values a loop sets after the loop from the subgroup's last
    // trip for lanes that left it earlier unless the loop's exit merges with another path.
    if (mode < DONE) {
      for (;;) {
        ++passes;
        // Transitions, no FK: finish and set up frames (a frame whose warm start converges at
        // once is finished in the same phase).
        for (;;) {
          ++passes;
          if (mode == FINISH) {
            if (retry && !best_converged) failed_target = vec4(target, 1.0);
            if (best_converged) warm_lambda = lambda_min;
            const bool held = ORIENTED
                                  ? ik_pose_blocked_by_box(lower, upper, q, columns, axes, residual)
                                  : ik_blocked_by_box(lower, upper, q, columns, residual.position);
            const uint status = beyond           ? IK_UNREACHABLE
                                : best_converged ? IK_CONVERGED
                                : held           ? IK_LIMIT_BOUND
                                                 : IK_ITERATION_CAP;
            const uint p = lane.first + f;
            store_joints(p, q);
            errors[p] = length(goal - effector);
            statuses[p] = status;
            if (ORIENTED) orientation_errors[p] = length(residual.orientation);
            ++f;
            mode = f < lane.n ? SETUP : DONE;
            // Near the loop limit: suspend the clip here, for the next dispatch to resume.
            if (SUSPENDABLE && mode == SETUP && passes >= push.suspend_after) mode = SUSPENDED;
          }
          if (mode == SETUP) {
            target = decode(lane.frame, demo_points[lane.c.demo_first_point + f].xyz);
            // The effector's world rotation target, in the base frame.
            if (ORIENTED) {
              const vec4 target_orientation = normalize(ik_quat_mul(
                  lane.target_rotation, demo_orientations[lane.c.demo_first_point + f]));
              goal_rotation = base_rotation_t * ik_quat_to_mat3(target_orientation);
            }
            goal = base_rotation_t * (target - lane.base[3].xyz);
            const vec3 pivot = ik_chain.dofs[0].offset_axis.xyz;
            const vec3 to_goal = goal - pivot;
            const float goal_distance = length(to_goal);
            const float aim_radius = (1.0 - IK_REACH_MARGIN) * ik_chain.reach;
            beyond = goal_distance > aim_radius;
            aim = beyond ? pivot + to_goal * (aim_radius / goal_distance) : goal;
            // Each DOF stays within max_velocity x frame_time of the previous frame's solution
            // (the joint limits only on the clip's first frame); the warm start q is within it.
            for (uint k = 0u; k < DOFS; ++k) {
              const vec4 lr = ik_chain.dofs[k].limits_rest;
              lower[k] = lr.x;
              upper[k] = lr.y;
              if (f > 0u && lane.c.frame_time > 0.0) {
                const float travel = lr.w * lane.c.frame_time;
                lower[k] = ik_max(lower[k], q[k] - travel);
                upper[k] = ik_min(upper[k], q[k] + travel);
              }
              anchor[k] = q[k];
            }
            retry = !beyond && (failed_target.w == 0.0 || length(target - failed_target.xyz) >
                                                              IK_RETRY_TRAVEL * ik_chain.reach);
            starts = f > 0u && lane.c.frame_time > 0.0 && push.bounded_seeds == 0u
                         ? 2u
                         : 2u + (ORIENTED ? IK_SEED_STARTS : IK_POSITION_SEED_STARTS);
            start = 0u;
            best_err = 0.0;
            best_converged = false;
            last_is_best = true;
            // The warm start's FK is the previous frame's (the same q, so the same values).
            residual = ORIENTED ? ik_pose_residual(aim, goal_rotation, effector, rotation)
                                : ik_position_residual(aim, effector);
            lambda = ORIENTED ? lambda_min : warm_lambda;
            step = 0u;
            stalled = false;
            mode = DESCEND;
            if (!ik_pose_descending(residual, step, stalled)) {
              end_start(residual.weighted, residual.converged, q, retry, f == 0u, starts, start,
                        restart_budget, best, best_err, best_converged, last_is_best, mode);
            }
          }
          if (mode != FINISH) break;
        }
        if (mode == DONE) {
          atomicAdd(queue.finished_clips, 1u);
          break;
        }
        if (mode == SUSPENDED) break;
        // While the queue has clips, the others stop for the lane whose clip is done to take one.
        if (queue_open && clip_lanes != subgroupBallotBitCount(subgroupBallot(true))) break;

        // Steps: each trip does one FK per lane, of the posture its own state asks for (a
        // descent's trial, a restart's start, or the frame's best restored). A lane whose frame
        // is solved waits for the next phase: the transitions (the output stores, the next
        // target's load) run once per phase instead of on every trip (lavapipe runs them under a
        // mask whether a lane needs them or not), while the other lanes go on with their own
        // frames and starts. Orientation-aware, the phase comes once a quarter of the subgroup's
        // lanes (at least one) wait; position-only, once the trips the waiting lanes have spent
        // waiting add up to two per lane of the subgroup (a phase costs about that), so that a
        // phase waits longer for lanes about to finish when many are waiting and the waits cost
        // little. Measured with bench_ik (lavapipe), frame-solves per CPU second:
        // friendly-orientation over the frame loop's with a phase once an eighth, a quarter or
        // half of the lanes wait, 1.96x, 1.94x, 1.89x with 8 lanes; 2.06x, 2.19x, 2.10x with 16;
        // all 8 lanes of 8 was slower than 4. Position-only, with the queue and 16 lanes, half
        // against a quarter: friendly 1.10x, hard 1.02x; waits adding up to two trips a lane
        // against half: friendly 1.28x, hard 1.01x (one trip: 1.22x, 0.96x; three: 1.16x, 0.94x;
        // three quarters of the lanes waiting: 1.09x, 0.90x).
        const uint lanes = subgroupBallotBitCount(subgroupBallot(true));
        const uint enough = max(1u, ORIENTED ? lanes / 4u : 2u * lanes);
        uint waited = 0u;  // position-only: the trips the waiting lanes have waited in all
        for (;;) {
          float trial[DOFS];
          uint freeze_passes;
          if (ORIENTED) {
            ik_pose_trial(mode == DESCEND, residual, lambda, lower, upper, anchor, q, columns, axes,
                          trial, freeze_passes);
          } else {
            ik_position_trial(mode == DESCEND, residual.position, residual.weighted, lambda, lower,
                              upper, anchor, q, columns, trial, freeze_passes);
          }
          if (SUSPENDABLE) {
            passes += 1u + subgroupMax(freeze_passes);
          } else {
            passes += DOFS + 2u;
          }
          float candidate[DOFS];
          for (uint k = 0u; k < DOFS; ++k) {
            candidate[k] = mode == DESCEND   ? trial[k]
                           : mode == RESTART ? ik_start_value(start, k, lower[k], upper[k])
                                             : best[k];
          }
          // The trial's FK goes to its own arrays, so a rejection keeps q's instead of redoing
          // the FK at q (the reference's way; same values).
          vec3 candidate_columns[DOFS];
          vec3 candidate_axes[DOFS];
          mat3 candidate_rotation;
          const vec3 candidate_effector =
              ik_forward_pose(candidate, candidate_columns, candidate_axes, candidate_rotation);
          const IkPoseResidual candidate_residual =
              ORIENTED
                  ? ik_pose_residual(aim, goal_rotation, candidate_effector, candidate_rotation)
                  : ik_position_residual(aim, candidate_effector);
          const bool take = mode != DESCEND || candidate_residual.weighted < residual.weighted;
          if (take) {
            for (uint k = 0u; k < DOFS; ++k) {
              q[k] = candidate[k];
              columns[k] = candidate_columns[k];
              axes[k] = candidate_axes[k];
            }
            effector = candidate_effector;
            rotation = candidate_rotation;
            residual = candidate_residual;
          }
          if (mode == DESCEND) {
            ++step;
            ++iterations;
            if (!ORIENTED && take && start == 0u) warm_lambda = lambda;
            lambda = take ? ik_max(lambda * IK_LAMBDA_SHRINK, lambda_min) : lambda * IK_LAMBDA_GROW;
            // No step reduces the error even this short: a stationary point (or rounding's
            // floor).
            stalled = !take && lambda > lambda_max;
            // Position-only, a stationary point of the box after a rejected step or an accepted
            // one from the second on (descend's test).
            if (!ORIENTED && !stalled && !residual.converged && (!take || step >= 2u)) {
              float gradient[DOFS];
              const float threshold = ik_position_gradient(columns, residual.position, gradient);
              stalled = ik_stationary_in_box(lower, upper, q, gradient, threshold);
            }
            stalled = stalled || (start > 0u && ik_stagnant(step, residual.weighted, checkpoint));
          } else if (mode == RESTART) {
            lambda = lambda_min;
            step = 0u;
            stalled = false;
            checkpoint = residual.weighted;
            mode = DESCEND;
          } else {
            mode = FINISH;
          }
          if (mode == DESCEND && !ik_pose_descending(residual, step, stalled)) {
            end_start(residual.weighted, residual.converged, q, retry, f == 0u, starts, start,
                      restart_budget, best, best_err, best_converged, last_is_best, mode);
          }
          // The exits close the body: every lane has a step to take on entry, and lavapipe runs
          // a loop's body once more under an empty mask when every lane leaves it at the top.
          if (mode == FINISH) break;
          const uint waiting = lanes - subgroupBallotBitCount(subgroupBallot(true));
          waited += waiting;
          if ((ORIENTED ? waiting : waited) >= enough) break;
        }
        if (SUSPENDABLE) passes = subgroupMax(passes);
      }
    }
    passes = subgroupMax(passes);
  }
  // Once per invocation, not in the loops: lavapipe runs the code under an `if` whether a lane
  // needs it or not.
  const uint subgroup_iterations = subgroupAdd(iterations);
  if (subgroupElect()) atomicAdd(queue.iterations, subgroup_iterations);
  if (SUSPENDABLE && mode == SUSPENDED) {
    resumes[lane.position] = IkResumeGpu(failed_target, f, restart_budget, warm_lambda, 0u);
    suspended_positions[push.suspended_first + atomicAdd(queue.suspended_clips, 1u)] =
        lane.position;
  }
}

void main() {
  // Most of a chunk's subgroups find the queue empty: leave before the chain's copy.
  if (queue.next_clip >= push.clip_count) return;
  ik_chain = chain;
  solve_queue();
}
