#pragma once
// The order a SIMT device runs a chunk's IK clips in. A subgroup of consecutive invocations (one
// clip each, frames in lockstep) runs until its slowest lane is done, so grouping clips of alike
// cost into the same subgroups raises lane efficiency; the outputs do not depend on the order.
#include <cstdint>
#include <vector>

#include "massreach/plan.hpp"

namespace massreach {

// The positions 0 .. range.count - 1 of the chunk's clips (clip = range.first + position) in the
// order to run them: by frame count, then by expected difficulty, ties by position. Difficulty is
// the angle, seen from the chain's first joint in the base frame, between the clip's last hand
// target and the effector of the posture at the middle of every DOF's limits: targets far from
// that direction need DOFs near their limits, where frames end LimitBound after long descents and
// restarts (bench_ik's hard job: 78% of its iterations). One decoded point per clip, no IK. Without
// IK in the plan, the chunk order. `order` is overwritten (its storage reused).
void difficulty_order(const JobPlan& plan, ClipRange range, std::vector<std::uint32_t>& order);

}  // namespace massreach
