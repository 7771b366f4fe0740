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

// Clip `clip` (demo * targets + target) of `job`: the hand path and, with IK, the solved frames.
// Reads job.demos, job.situations, job.spec.options and job.plan.ik only. With `follow` (the
// checked side's joints of this clip), each frame is solved from follow's previous frame
// (solve_clip's teacher forcing): the reference verifies frame by frame.
void independent_reference_clip(const PreparedJob& job, std::uint64_t clip, IkWorkspace& ws,
                                ClipReference& out, std::span<const double> follow = {});

}  // namespace massreach
