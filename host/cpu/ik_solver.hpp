#pragma once
// The damped-least-squares solver behind solve_frame(), generic over the scalar: the CPU reference
// runs it in double, and a test runs it in float to measure how often float (as the GPU computes,
// shaders/ik_solve.glsl) and double agree. Keep the two in step: same constants, same order.
//
// Per frame, in the base frame of the chain (base must be rigid):
//   aim   = the target, or, beyond the aim radius R = (1 - kReachMargin) reach from the first
//           joint, the point at distance R towards it (the arm stretches toward it);
//   q     = clamp(q, lower, upper); one FK + Jacobian; err = |aim - effector|.
//   while err > tolerance and iterations < max_iterations:
//     e    = aim - effector, clamped to length kErrorClamp reach (Buss: big jumps in stages);
//     z_k  = pull (rest_k - q_k), pull = gain min(1, err / (kNullErrorScale reach))
//            (lambda_min / lambda)^2: the pull fades as the error does, so the null-space motion's
//            second-order error never keeps the solve from converging, and fades as damping grows;
//     y    = (J J^T + lambda^2 I)^-1 (e - J z) over the unfrozen columns (3x3, by the
//            adjugate);
//     dq_k = J_k . y + z_k  (= damped J^+ e + (I - J^+ J) z, without the n x n matrix);
//     a DOF on a limit whose dq_k points outward is frozen for this iteration and y is re-solved
//     without its column (the set is rebuilt each iteration, so a DOF leaves its limit as soon as
//     the step points inside); dq is scaled so max |dq_k| <= max_step;
//     trial = clamp(q + dq); FK at the trial. If its error is smaller: accept (its FK is the next
//     iteration's), lambda = max(lambda kLambdaShrink, lambda_min). Else reject, recompute the FK
//     at q, lambda *= kLambdaGrow, and stop as stalled once lambda > lambda_max.
//   lambda starts each frame at lambda_min = kLambdaMin reach; lambda_max = kLambdaMax reach.
// Statuses: see IkStatus in massreach/ik.hpp.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <span>

#include <glm/geometric.hpp>
#include <glm/mat3x3.hpp>
#include <glm/mat4x4.hpp>
#include <glm/vec3.hpp>

#include "massreach/error.hpp"
#include "massreach/ik.hpp"

namespace massreach::detail {

// All relative to the chain's reach, so they hold for any arm size and unit.
inline constexpr double kReachMargin = 1e-4;  // aim short of full stretch, where J is singular
inline constexpr double kLambdaMin = 5e-3;
inline constexpr double kLambdaMax = 10.0;  // J J^T <= n reach^2: far past any useful damping
inline constexpr double kLambdaGrow = 4.0;
inline constexpr double kLambdaShrink = 0.5;
inline constexpr double kErrorClamp = 0.25;
inline constexpr double kNullErrorScale = 0.02;

template <class T>
using Vec3 = glm::vec<3, T, glm::defaultp>;

// Forward kinematics and the Jacobian in one pass, in the base frame (the first DOF's offset is
// from the base origin). Fills columns[k] = axis_k x (effector - joint_k) when columns is not
// empty; joints is scratch. Returns the effector.
template <class T>
Vec3<T> forward(const ChainModel& chain, const T* q, Vec3<T>* columns, Vec3<T>* joints) {
  glm::mat<3, 3, T, glm::defaultp> r(T(1));
  Vec3<T> t(T(0));
  const std::size_t n = chain.dofs.size();
  for (std::size_t k = 0; k < n; ++k) {
    const ChainDof& dof = chain.dofs[k];
    t += r * Vec3<T>(dof.offset);
    const T c = std::cos(q[k]);
    const T s = std::sin(q[k]);
    // Right-handed rotation about local axis a: only the other two columns change.
    const int i = (dof.axis + 1) % 3;
    const int j = (dof.axis + 2) % 3;
    const Vec3<T> ri = r[i];
    r[i] = c * ri + s * r[j];
    r[j] = c * r[j] - s * ri;
    if (columns != nullptr) {
      columns[k] = r[dof.axis];
      joints[k] = t;
    }
  }
  const Vec3<T> effector = t + r * Vec3<T>(chain.effector_offset);
  if (columns != nullptr) {
    for (std::size_t k = 0; k < n; ++k) columns[k] = glm::cross(columns[k], effector - joints[k]);
  }
  return effector;
}

// Solves A y = r for symmetric positive definite A (upper triangle a00..a22; lambda^2 I included)
// by the adjugate: y = adj(A) r / det(A). One division and short dependency chains, where a
// Cholesky factorisation chains 3 square roots and 9 divisions: the GPU, latency-bound on this
// solve, runs it once or more per iteration.
template <class T>
Vec3<T> solve_spd3(const std::array<T, 6>& a, const Vec3<T>& r) {
  const T c00 = a[3] * a[5] - a[4] * a[4];
  const T c01 = a[2] * a[4] - a[1] * a[5];
  const T c02 = a[1] * a[4] - a[2] * a[3];
  const T c11 = a[0] * a[5] - a[2] * a[2];
  const T c12 = a[1] * a[2] - a[0] * a[4];
  const T c22 = a[0] * a[3] - a[1] * a[1];
  const T det = a[0] * c00 + a[1] * c01 + a[2] * c02;
  return Vec3<T>(c00 * r.x + c01 * r.y + c02 * r.z, c01 * r.x + c11 * r.y + c12 * r.z,
                 c02 * r.x + c12 * r.y + c22 * r.z) /
         det;
}

inline void check_pose(const ChainModel& chain, std::size_t q_size) {
  if (chain.dofs.empty() || chain.dofs.size() > kMaxChainDofs) {
    throw Error("IK chain must have 1 to 16 DOFs");
  }
  if (q_size != chain.dofs.size()) {
    throw Error("IK joint vector size differs from the chain's DOF count");
  }
}

template <class T>
FrameSolve solve(const ChainModel& chain, const IkSettings& settings, const glm::dmat4& base,
                 const glm::dvec3& target, std::span<T> q, Vec3<T>* columns, Vec3<T>* joints) {
  check_pose(chain, q.size());
  const std::size_t n = chain.dofs.size();

  const glm::dmat3 base_rotation(base);
  const Vec3<T> goal(glm::transpose(base_rotation) * (target - glm::dvec3(base[3])));
  const T reach = T(chain_reach(chain));
  const T tolerance = T(settings.tolerance);
  const T max_step = T(settings.max_step);
  const T lambda_min = T(kLambdaMin) * reach;
  const T lambda_max = T(kLambdaMax) * reach;
  const T error_clamp = T(kErrorClamp) * reach;
  const T null_scale = T(kNullErrorScale) * reach;

  const Vec3<T> pivot(chain.dofs[0].offset);
  const Vec3<T> to_goal = goal - pivot;
  const T distance = glm::length(to_goal);
  const T aim_radius = (T(1) - T(kReachMargin)) * reach;
  const bool beyond = distance > aim_radius;
  const Vec3<T> aim = beyond ? pivot + to_goal * (aim_radius / distance) : goal;

  std::array<T, kMaxChainDofs> lower{}, upper{}, rest{}, dq{}, trial{};
  for (std::size_t k = 0; k < n; ++k) {
    lower[k] = T(chain.dofs[k].lower);
    upper[k] = T(chain.dofs[k].upper);
    rest[k] = T(chain.dofs[k].rest);
    q[k] = std::clamp(q[k], lower[k], upper[k]);
  }

  Vec3<T> effector = forward(chain, q.data(), columns, joints);
  T error = glm::length(aim - effector);
  T lambda = lambda_min;
  std::uint32_t frozen = 0;  // bit k: DOF k sits on a limit and this iteration's step pushes out
  bool stalled = false;
  std::uint32_t iterations = 0;
  while (error > tolerance && iterations < settings.max_iterations) {
    ++iterations;
    Vec3<T> e = aim - effector;
    if (error > error_clamp) e *= error_clamp / error;
    const T damping = lambda_min / lambda;
    const T pull =
        T(settings.null_space_gain) * std::min(T(1), error / null_scale) * damping * damping;

    frozen = 0;
    Vec3<T> y;
    for (;;) {
      std::array<T, 6> a{lambda * lambda, T(0), T(0), lambda * lambda, T(0), lambda * lambda};
      Vec3<T> rhs = e;
      for (std::size_t k = 0; k < n; ++k) {
        if ((frozen >> k) & 1u) continue;
        const Vec3<T>& jk = columns[k];
        a[0] += jk.x * jk.x;
        a[1] += jk.x * jk.y;
        a[2] += jk.x * jk.z;
        a[3] += jk.y * jk.y;
        a[4] += jk.y * jk.z;
        a[5] += jk.z * jk.z;
        dq[k] = pull * (rest[k] - q[k]);
        rhs -= jk * dq[k];
      }
      y = solve_spd3(a, rhs);
      std::uint32_t newly_frozen = 0;
      for (std::size_t k = 0; k < n; ++k) {
        if ((frozen >> k) & 1u) continue;
        const T step = glm::dot(columns[k], y) + dq[k];
        if ((q[k] <= lower[k] && step < T(0)) || (q[k] >= upper[k] && step > T(0))) {
          newly_frozen |= 1u << k;
        }
      }
      if (newly_frozen == 0) break;
      frozen |= newly_frozen;
    }

    T largest = T(0);
    for (std::size_t k = 0; k < n; ++k) {
      dq[k] = ((frozen >> k) & 1u) ? T(0) : glm::dot(columns[k], y) + dq[k];
      largest = std::max(largest, std::abs(dq[k]));
    }
    const T scale = largest > max_step ? max_step / largest : T(1);
    for (std::size_t k = 0; k < n; ++k) {
      trial[k] = std::clamp(q[k] + scale * dq[k], lower[k], upper[k]);
    }

    const Vec3<T> trial_effector = forward(chain, trial.data(), columns, joints);
    const T trial_error = glm::length(aim - trial_effector);
    if (trial_error < error) {
      std::copy_n(trial.begin(), n, q.begin());
      effector = trial_effector;
      error = trial_error;
      lambda = std::max(lambda * T(kLambdaShrink), lambda_min);
    } else {
      // The trial's FK overwrote the Jacobian; rejections are rare on smooth input.
      forward(chain, q.data(), columns, joints);
      lambda *= T(kLambdaGrow);
      if (lambda > lambda_max) {
        stalled = true;
        break;
      }
    }
  }

  FrameSolve result;
  result.error = double(glm::length(goal - effector));
  result.iterations = iterations;
  if (beyond) {
    result.status = IkStatus::Unreachable;
  } else if (error <= tolerance) {
    result.status = IkStatus::Converged;
  } else if (frozen != 0) {
    result.status = IkStatus::LimitBound;
  } else if (stalled) {
    result.status = IkStatus::Unreachable;
  } else {
    result.status = IkStatus::IterationCap;
  }
  return result;
}

}  // namespace massreach::detail
