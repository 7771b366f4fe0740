#pragma once
// The order a SIMT device runs a chunk's IK clips in. A subgroup of consecutive invocations (one
// clip each, frames in lockstep) runs until its slowest lane is done, so grouping clips of alike
// cost into the same subgroups raises lane efficiency; the outputs do not depend on the order.
#include <cstdint>
#include <vector>

#include "massreach/plan.hpp"

namespace massreach {

// The positions 0 .. range.count - 1 of the chunk's clips (clip = range.first + position) in the
// order to run them, for subgroups of `lanes` invocations. Sorted by frame count, then by expected
// difficulty, ties by position; then cut into runs of `lanes` (one subgroup each) that are dealt
// in bit-reversed order of their rank (the partial run last), so that every contiguous share of
// the dispatch holds runs from the whole range of difficulty: lavapipe gives each of its threads
// one contiguous block of work-groups, and sorted runs alone left one thread the hard half.
// Difficulty is the angle, seen from the chain's first joint in the base frame, between the clip's
// last hand target and the effector of the posture at the middle of every DOF's limits: targets
// far from that direction need DOFs near their limits, where frames end LimitBound after long
// descents and restarts (bench_ik's hard job: 67% of its iterations). One decoded point per clip,
// no IK. Without IK in the plan, the chunk order. `order` is overwritten (its storage reused).
void difficulty_order(const JobPlan& plan, ClipRange range, std::uint32_t lanes,
                      std::vector<std::uint32_t>& order);

}  // namespace massreach
