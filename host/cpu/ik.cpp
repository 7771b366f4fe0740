// The IK solver of the CPU reference, in double (the algorithm is in cpu/ik_solver.hpp).
#include <algorithm>
#include <array>
#include <cmath>
#include <memory>
#include <string>
#include <vector>

#include <glm/geometric.hpp>

#include "cpu/ik_solver.hpp"
#include "cpu/repair.hpp"
#include "layout.h"
#include "massreach/error.hpp"
#include "massreach/ik.hpp"

namespace massreach {

static_assert(MASSREACH_MAX_CHAIN_DOFS == kMaxChainDofs);

const char* to_string(IkStatus status) {
  switch (status) {
    case IkStatus::Converged:
      return "converged";
    case IkStatus::IterationCap:
      return "iteration-cap";
    case IkStatus::Unreachable:
      return "unreachable";
    case IkStatus::LimitBound:
      return "limit-bound";
  }
  return "unknown";
}

double chain_reach(const ChainModel& chain) {
  double reach = glm::length(chain.effector_offset);
  for (std::size_t k = 1; k < chain.dofs.size(); ++k) reach += glm::length(chain.dofs[k].offset);
  return reach;
}

glm::dvec3 effector_position(const ChainModel& chain, const glm::dmat4& base,
                             std::span<const double> q) {
  detail::check_pose(chain, q.size());
  const glm::dvec3 local = detail::forward<double>(chain, q.data(), nullptr, nullptr);
  return glm::dvec3(base * glm::dvec4(local, 1.0));
}

glm::dquat effector_rotation(const ChainModel& chain, const glm::dmat4& base,
                             std::span<const double> q) {
  detail::check_pose(chain, q.size());
  std::array<glm::dvec3, kMaxChainDofs> columns, joints, axes;
  glm::dmat3 rotation(1.0);
  detail::forward<double>(chain, q.data(), columns.data(), joints.data(), axes.data(), &rotation);
  return glm::normalize(glm::quat_cast(glm::dmat3(base) * rotation));
}

double rotation_angle(const glm::dquat& a, const glm::dquat& b) {
  const glm::dquat d = glm::normalize(glm::conjugate(a) * b);
  const double s = glm::length(glm::dvec3(d.x, d.y, d.z));
  return 2.0 * std::atan2(s, std::abs(d.w));
}

void position_jacobian(const ChainModel& chain, const glm::dmat4& base, std::span<const double> q,
                       IkWorkspace& ws, std::span<double> jacobian) {
  detail::check_pose(chain, q.size());
  const std::size_t n = chain.dofs.size();
  if (jacobian.size() != 3 * n) throw Error("IK Jacobian must hold 3 x dofs values");
  detail::forward<double>(chain, q.data(), ws.columns.data(), ws.joints.data());
  // Columns are directions: the base's linear part carries them to the world.
  const glm::dmat3 linear(base);
  for (std::size_t k = 0; k < n; ++k) {
    const glm::dvec3 column = linear * ws.columns[k];
    jacobian[k] = column.x;
    jacobian[n + k] = column.y;
    jacobian[2 * n + k] = column.z;
  }
}

FrameSolve solve_frame(const ChainModel& chain, const IkSettings& settings, const glm::dmat4& base,
                       const glm::dvec3& target, std::span<double> q, IkWorkspace& ws,
                       double step_time) {
  detail::ClipState clip_state{.budget = ~std::uint32_t{0}};
  return detail::solve<double>(chain, settings, base, target, q, step_time, clip_state,
                               ws.columns.data(), ws.joints.data());
}

FrameSolve solve_frame(const ChainModel& chain, const IkSettings& settings, const glm::dmat4& base,
                       const glm::dvec3& target, const glm::dquat& target_orientation,
                       std::span<double> q, IkWorkspace& ws, double step_time) {
  detail::ClipState clip_state{.budget = ~std::uint32_t{0}};
  return detail::solve<double>(chain, settings, base, target, q, step_time, clip_state,
                               ws.columns.data(), ws.joints.data(), &target_orientation,
                               ws.axes.data());
}

// Radians: float rounding of a joint limit of a few radians (2^-22 x 4, with margin).
constexpr double kOnLimit = 1e-6;

void solve_clip(const ChainModel& chain, const IkSettings& settings, const glm::dmat4& base,
                std::span<const glm::dvec3> targets, double frame_time,
                std::span<const double> start, std::span<double> joints,
                std::span<FrameSolve> solves, IkWorkspace& ws, std::span<const double> follow,
                ClipStart from, std::span<const glm::dquat> orientations) {
  const std::size_t dofs = chain.dofs.size();
  if (start.size() != dofs || joints.size() != targets.size() * dofs ||
      solves.size() != targets.size() || (!follow.empty() && follow.size() != joints.size())) {
    throw Error(
        "solve_clip: start, joints, solves and follow must match the chain and the frame count");
  }
  const bool oriented = settings.orientation_weight > 0.0;
  if (oriented && orientations.size() != targets.size()) {
    throw Error("solve_clip: orientation-aware IK needs one orientation target per frame");
  }
  std::array<double, kMaxChainDofs> q{};
  std::copy(start.begin(), start.end(), q.begin());
  detail::ClipState clip_state;
  for (std::size_t f = 0; f < targets.size(); ++f) {
    // A non-finite followed posture is not followed: that frame of the followed solve is wrong
    // on its own, and this one starts from the reference's own posture.
    if (f > 0 && !follow.empty()) {
      const std::span<const double> followed = follow.subspan((f - 1) * dofs, dofs);
      if (std::all_of(followed.begin(), followed.end(),
                      [](double v) { return std::isfinite(v); })) {
        std::copy(followed.begin(), followed.end(), q.begin());
        // A followed value within float rounding of a joint limit is on it, as it was for the
        // followed (float) solve.
        for (std::size_t k = 0; k < dofs; ++k) {
          const ChainDof& dof = chain.dofs[k];
          if (std::abs(q[k] - dof.lower) <= kOnLimit) q[k] = dof.lower;
          if (std::abs(q[k] - dof.upper) <= kOnLimit) q[k] = dof.upper;
        }
      }
    }
    const std::span<double> pose(q.data(), dofs);
    // The velocity bound holds between the clip's frames, and from `start` to the first one only
    // when the arm was holding it.
    const bool bounded = f > 0 || from == ClipStart::Held;
    solves[f] = detail::solve<double>(
        chain, settings, base, targets[f], pose, bounded ? frame_time : 0.0, clip_state,
        ws.columns.data(), ws.joints.data(), oriented ? &orientations[f] : nullptr, ws.axes.data());
    solves[f].from = bounded ? SolvedFrom::Previous : SolvedFrom::LimitsOnly;
    std::copy(pose.begin(), pose.end(), joints.begin() + std::ptrdiff_t(f * dofs));
  }
  if (follow.empty() && settings.repairs > 0) {
    repair_clip(chain, settings, base, targets, frame_time, start, from, joints, solves, ws,
                orientations);
  }
}

void solve_clip_following_next(const ChainModel& chain, const IkSettings& settings,
                               const glm::dmat4& base, std::span<const glm::dvec3> targets,
                               double frame_time, std::span<double> joints,
                               std::span<FrameSolve> solves, IkWorkspace& ws,
                               std::span<const double> follow,
                               std::span<const glm::dquat> orientations) {
  const std::size_t dofs = chain.dofs.size();
  const auto reverse_frames = [dofs](std::span<double> values) {
    for (std::size_t a = 0, b = values.size() / dofs; a + 1 < b; ++a, --b) {
      std::swap_ranges(values.begin() + std::ptrdiff_t(a * dofs),
                       values.begin() + std::ptrdiff_t((a + 1) * dofs),
                       values.begin() + std::ptrdiff_t((b - 1) * dofs));
    }
  };
  const std::vector<glm::dvec3> path(targets.rbegin(), targets.rend());
  const std::vector<glm::dquat> turns(orientations.rbegin(), orientations.rend());
  std::vector<double> backward(follow.begin(), follow.end());
  reverse_frames(backward);
  solve_clip(chain, settings, base, path, frame_time, rest_posture(chain), joints, solves, ws,
             backward, ClipStart::Rest, turns);
  reverse_frames(joints);
  std::reverse(solves.begin(), solves.end());
  for (FrameSolve& solve : solves) {
    if (solve.from == SolvedFrom::Previous) solve.from = SolvedFrom::Next;
  }
}

std::uint32_t repair_clip(const ChainModel& chain, const IkSettings& settings,
                          const glm::dmat4& base, std::span<const glm::dvec3> targets,
                          double frame_time, std::span<const double> start, ClipStart from,
                          std::span<double> joints, std::span<FrameSolve> solves, IkWorkspace& ws,
                          std::span<const glm::dquat> orientations) {
  const std::size_t dofs = chain.dofs.size();
  const std::size_t frames = targets.size();
  if (start.size() != dofs || joints.size() != frames * dofs || solves.size() != frames) {
    throw Error("repair_clip: start, joints and solves must match the chain and the frame count");
  }
  const bool oriented = settings.orientation_weight > 0.0;
  if (oriented && orientations.size() != frames) {
    throw Error("repair_clip: orientation-aware IK needs one orientation target per frame");
  }
  // The reach map is fetched only for a clip with a frame to repair (Cursor: never the first):
  // a job that misses none builds none.
  if (std::none_of(solves.begin() + std::ptrdiff_t(std::min<std::size_t>(frames, 1)), solves.end(),
                   [](const FrameSolve& s) { return repair::missed(s.status); })) {
    return 0;
  }
  const std::shared_ptr<const ReachMap> map = reach_map(chain);
  const auto solve_at = [&](std::size_t f, std::span<double> q, double step_time,
                            detail::ClipState& clip_state) {
    return detail::solve<double>(chain, settings, base, targets[f], q, step_time, clip_state,
                                 ws.columns.data(), ws.joints.data(),
                                 oriented ? &orientations[f] : nullptr, ws.axes.data());
  };
  const std::vector<double> rest = rest_posture(chain);
  const double reach = chain_reach(chain);
  std::vector<double> spliced;
  std::vector<FrameSolve> spliced_solves;
  std::array<double, kMaxChainDofs> anchor{}, back{}, ahead{};
  repair::Cursor cursor;
  std::uint32_t kept = 0;
  for (std::size_t at;
       (at = cursor.candidate(targets, solves, settings.repairs, reach, *map, base)) < frames;) {
    // Each stretch is a clip of its own solved from rest, the anchor its first frame: the
    // backward one goes on with the anchor's ClipState, the forward one with a copy of it.
    std::copy(rest.begin(), rest.end(), anchor.begin());
    const std::span<double> anchor_pose(anchor.data(), dofs);
    detail::ClipState back_state;
    const FrameSolve anchored = solve_at(at, anchor_pose, 0.0, back_state);
    if (anchored.status != IkStatus::Converged) {
      solves[at].iterations += anchored.iterations;
      cursor.anchor_failed(targets[at]);
      continue;
    }
    detail::ClipState ahead_state = back_state;
    std::copy(anchor.begin(), anchor.end(), back.begin());
    std::copy(anchor.begin(), anchor.end(), ahead.begin());
    const auto step = [&](std::array<double, kMaxChainDofs>& q, detail::ClipState& clip_state) {
      return [&](std::size_t f, std::span<double> out) {
        const std::span<double> current(q.data(), dofs);
        const FrameSolve solved = solve_at(f, current, frame_time, clip_state);
        std::copy(current.begin(), current.end(), out.begin());
        return solved;
      };
    };
    kept +=
        repair::splice(chain, frame_time, start, from, joints, solves, at, anchor_pose, anchored,
                       spliced, spliced_solves, step(back, back_state), step(ahead, ahead_state));
    cursor.attempted();
  }
  return kept;
}

}  // namespace massreach
