#pragma once
// The order a SIMT device takes a chunk's IK clips in. The lanes of a subgroup each take the
// queue's next clip once their own is done, so the subgroup's lanes are busy until the queue runs
// out; with the costly clips first, its last clips are quick ones, and the lanes end close
// together. The outputs do not depend on the order.
#include <cstdint>
#include <vector>

#include "massreach/plan.hpp"

namespace massreach {

// The positions 0 .. range.count - 1 of the chunk's clips (clip = range.first + position) in the
// order to run them: by frame count, then by expected difficulty, both descending, ties by
// position. Difficulty is the angle, seen from the chain's first joint in the base frame, between
// the clip's last hand target and the effector of the posture at the middle of every DOF's limits:
// targets far from that direction need DOFs near their limits, where frames end LimitBound after
// long descents and restarts (bench_ik's hard job: 67% of its iterations). One decoded point per
// clip, no IK. Without IK in the plan, the chunk order. `order` is overwritten (its storage
// reused).
void difficulty_order(const JobPlan& plan, ClipRange range, std::vector<std::uint32_t>& order);

}  // namespace massreach
