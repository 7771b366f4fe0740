// The IK solver of the CPU reference, in double (the algorithm is in cpu/ik_solver.hpp).
#include <algorithm>
#include <array>
#include <cmath>
#include <string>
#include <vector>

#include <glm/geometric.hpp>

#include "cpu/ik_solver.hpp"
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
  detail::RestartState restarts{.budget = ~std::uint32_t{0}};
  return detail::solve<double>(chain, settings, base, target, q, step_time, restarts,
                               ws.columns.data(), ws.joints.data());
}

FrameSolve solve_frame(const ChainModel& chain, const IkSettings& settings, const glm::dmat4& base,
                       const glm::dvec3& target, const glm::dquat& target_orientation,
                       std::span<double> q, IkWorkspace& ws, double step_time) {
  detail::RestartState restarts{.budget = ~std::uint32_t{0}};
  return detail::solve<double>(chain, settings, base, target, q, step_time, restarts,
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
  detail::RestartState restarts;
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
        chain, settings, base, targets[f], pose, bounded ? frame_time : 0.0, restarts,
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
  const auto solve_at = [&](std::size_t f, std::span<double> q, double step_time,
                            detail::RestartState& restarts) {
    return detail::solve<double>(chain, settings, base, targets[f], q, step_time, restarts,
                                 ws.columns.data(), ws.joints.data(),
                                 oriented ? &orientations[f] : nullptr, ws.axes.data());
  };
  const auto within_bound = [&](std::span<const double> a, std::span<const double> b) {
    if (frame_time <= 0.0) return true;
    for (std::size_t k = 0; k < dofs; ++k) {
      if (std::abs(a[k] - b[k]) > chain.dofs[k].max_velocity * frame_time) return false;
    }
    return true;
  };
  const auto missed = [](IkStatus s) {
    return s == IkStatus::IterationCap || s == IkStatus::LimitBound;
  };
  const auto converged_from = [](std::span<const FrameSolve> s, std::size_t first) {
    return std::count_if(s.begin() + std::ptrdiff_t(first), s.end(),
                         [](const FrameSolve& v) { return v.status == IkStatus::Converged; });
  };
  const auto iterations_over = [](std::span<const FrameSolve> s, std::size_t first,
                                  std::size_t end) {
    std::uint64_t sum = 0;
    for (std::size_t f = first; f < end; ++f) sum += s[f].iterations;
    return sum;
  };
  const auto pose = [dofs](std::span<double> all, std::size_t f) {
    return all.subspan(f * dofs, dofs);
  };

  const std::vector<double> rest = rest_posture(chain);
  const double reach = chain_reach(chain);
  std::vector<double> spliced(joints.size());
  std::vector<FrameSolve> spliced_solves(frames);
  std::array<double, kMaxChainDofs> q{};
  std::array<double, kMaxChainDofs> anchor{};
  bool has_failed = false;
  glm::dvec3 failed_target{0.0};
  std::uint32_t tried = 0, kept = 0;
  for (std::size_t at = 1; at < frames && tried < settings.repairs; ++at) {
    if (!missed(solves[at].status)) continue;
    if (has_failed && glm::length(targets[at] - failed_target) <= kIkRetryTravel * reach) continue;
    std::copy(rest.begin(), rest.end(), anchor.begin());
    const std::span<double> anchor_pose(anchor.data(), dofs);
    detail::RestartState anchor_restarts;
    FrameSolve anchored = solve_at(at, anchor_pose, 0.0, anchor_restarts);
    anchored.from = SolvedFrom::LimitsOnly;
    if (anchored.status != IkStatus::Converged) {
      has_failed = true;
      failed_target = targets[at];
      solves[at].iterations += anchored.iterations;
      continue;
    }
    ++tried;
    std::copy(joints.begin(), joints.end(), spliced.begin());
    std::copy(solves.begin(), solves.end(), spliced_solves.begin());
    spliced_solves[at] = anchored;
    std::copy(anchor_pose.begin(), anchor_pose.end(), pose(spliced, at).begin());

    // Backward from the anchor until the path meets the forward pass's within the bound.
    const std::span<double> current(q.data(), dofs);
    std::copy(anchor_pose.begin(), anchor_pose.end(), q.begin());
    detail::RestartState back_restarts;
    std::size_t first = at;
    bool met = false;
    while (first > 0 && !met) {
      --first;
      spliced_solves[first] = solve_at(first, current, frame_time, back_restarts);
      spliced_solves[first].from = SolvedFrom::Next;
      std::copy(current.begin(), current.end(), pose(spliced, first).begin());
      met = first == 0 ? from == ClipStart::Rest || within_bound(current, start)
                       : within_bound(current, pose(joints, first - 1));
    }
    std::copy(anchor_pose.begin(), anchor_pose.end(), q.begin());
    // Forward from the anchor until the path rejoins the forward pass's: at a frame that converged
    // there, within the bound of the new posture before it (its status holds in any box).
    detail::RestartState ahead_restarts;
    std::size_t last = at;
    while (met && last + 1 < frames) {
      if (solves[last + 1].status == IkStatus::Converged &&
          within_bound(current, pose(joints, last + 1))) {
        break;
      }
      ++last;
      spliced_solves[last] = solve_at(last, current, frame_time, ahead_restarts);
      std::copy(current.begin(), current.end(), pose(spliced, last).begin());
    }

    // The work either way, so that the iterations still add up to all of it.
    const std::uint64_t old_work = iterations_over(solves, first, last + 1);
    const std::uint64_t new_work = iterations_over(spliced_solves, first, met ? last + 1 : at + 1);
    if (met && converged_from(spliced_solves, first) > converged_from(solves, first)) {
      spliced_solves[at].iterations += static_cast<std::uint32_t>(old_work);
      std::copy(spliced.begin(), spliced.end(), joints.begin());
      std::copy(spliced_solves.begin(), spliced_solves.end(), solves.begin());
      ++kept;
    } else {
      solves[at].iterations += static_cast<std::uint32_t>(new_work);
    }
  }
  return kept;
}

}  // namespace massreach
