#pragma once
// The built-in job: what `massreach retarget` runs when no demos or targets are given.
#include <cstdint>

#include "massreach/job.hpp"
#include "massreach/plan.hpp"

namespace massreach {

// Minimum-jerk reaches (Flash & Hogan 1985) through a via point, 120 Hz, each towards a different
// object, recorded by an actor built like the built-in human, standing at the origin facing +Z.
DemoSet default_demos();

// A grid of object positions and orientations within reach of the built-in human standing at the
// origin; shoulder and start hand are left to its forward kinematics.
TargetSet default_targets();

// A job for benchmarks and tests at scale: the built-in demos, cut to their first `max_frames`
// samples (0: whole), replayed object-hand against `target_count` random objects near the built-in
// human's right arm (the same ones for the same seed), with IK of its RightArm -> RightHand_end
// chain under the default limits, the human standing at the origin.
JobPlan random_reach_plan(std::uint64_t target_count, std::uint32_t max_frames, std::uint64_t seed);

// A hard job for the IK (issue 6): the whole built-in demos replayed under `frame` against
// `target_count` objects spread uniformly within `radius` of the standing human's right shoulder,
// turned at random about +Y; many replayed paths leave the arm's reach or its limits.
JobPlan spread_reach_plan(std::uint64_t target_count, FrameKind frame, double radius,
                          std::uint64_t seed);

// `plan` (with IK) solving for the hand's orientation too, at `orientation_weight`. The built-in
// demos carry no orientations, so they are synthesised: every sample's hand orientation is the
// effector's rotation at the rest posture in target 0's situation, encoded in target 0's frame;
// each target then asks for that orientation turned by its frame change (reachable or not).
JobPlan with_rest_orientation(const JobPlan& plan, double orientation_weight);

}  // namespace massreach
