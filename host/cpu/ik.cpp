// The IK solver of the CPU reference, in double (the algorithm is in cpu/ik_solver.hpp).
#include <algorithm>
#include <array>
#include <cmath>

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

// Radians: float rounding of a joint limit of a few radians (2^-22 x 4, with margin).
constexpr double kOnLimit = 1e-6;

void solve_clip(const ChainModel& chain, const IkSettings& settings, const glm::dmat4& base,
                std::span<const glm::dvec3> targets, double frame_time,
                std::span<const double> start, std::span<double> joints,
                std::span<FrameSolve> solves, IkWorkspace& ws, std::span<const double> follow,
                ClipStart from) {
  const std::size_t dofs = chain.dofs.size();
  if (start.size() != dofs || joints.size() != targets.size() * dofs ||
      solves.size() != targets.size() || (!follow.empty() && follow.size() != joints.size())) {
    throw Error(
        "solve_clip: start, joints, solves and follow must match the chain and the frame count");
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
    solves[f] =
        detail::solve<double>(chain, settings, base, targets[f], pose, bounded ? frame_time : 0.0,
                              restarts, ws.columns.data(), ws.joints.data());
    std::copy(pose.begin(), pose.end(), joints.begin() + std::ptrdiff_t(f * dofs));
  }
}

}  // namespace massreach
