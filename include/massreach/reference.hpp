#pragma once
// The independent reference (host/reference/): each clip computed from the definitions of
// DESIGN.md s.1 in double, from the demos and the resolved situations, without the plan the
// backends share (its encoded points and target frames). A frame bug in the plan or the decode
// kernels then shows up as a difference instead of being computed twice. IK still calls
// solve_clip(): the solver is shared by design, its GPU mirror is what is checked.
#include <cstdint>
#include <span>

#include "massreach/backend.hpp"
#include "massreach/plan.hpp"

namespace massreach {

// Which neighbour of each frame a followed solve starts from: the previous frame, as the forward
// pass solves it, or the next one, as a repair's backward pass does (repair_clip).
enum class FollowFrom { Previous, Next };

// Clip `clip` (demo * targets + target) of `job`: the hand path and, with IK, the solved frames.
// Reads job.demos, job.situations, job.spec.options and job.plan.ik only. With `follow` (the
// checked side's joints of this clip), each frame is solved from follow's previous frame, or with
// FollowFrom::Next its next one (solve_clip's teacher forcing, on the clip reversed): the
// reference verifies frame by frame.
void independent_reference_clip(const PreparedJob& job, std::uint64_t clip, IkWorkspace& ws,
                                ClipReference& out, std::span<const double> follow = {},
                                FollowFrom direction = FollowFrom::Previous);

}  // namespace massreach
