#pragma once
// The damped-least-squares solver behind solve_frame(), generic over the scalar: the CPU reference
// runs it in double, and a test runs it in float to measure how often float (as the GPU computes,
// shaders/ik_solve.glsl) and double agree. Keep the two in step: same constants, same order.
//
// Per frame, in the base frame of the chain (base must be rigid):
//   aim   = the target, or, beyond the aim radius R = (1 - kReachMargin) reach from the first
//           joint, the point at distance R towards it (the arm stretches toward it);
//   q     = clamp(q, lower, upper); the box = the limits, narrowed after a clip's first frame to
//           q +- max_velocity step_time (the velocity bound); anchor = q.
//   starts, in order: q, rest (charged but not run where it is q), kIkSeedStarts fixed postures
//   (seed_start; kIkPositionSeedStarts of them position-only), each clamped into the box; each
//   runs `descend` (below) until the aim is within tolerance; the posture with the smallest error
//   is kept (the earliest on ties within kIkTieRelative). Restarts only within the aim radius,
//   only while the clip's restart budget (kIkRestartBudget iterations, each restart charged
//   max_iterations) lasts, and not while the target is within kIkRetryTravel reach of the last
//   target whose restarts all failed (ClipState). With repairs (settings.repairs > 0) a frame
//   within the velocity bound (step_time > 0) restarts from the rest posture alone: its box is a
//   few degrees wide, where the seeds found little that the repairs, which search within the
//   limits alone, do not.
//   descend: one FK + Jacobian; err = |aim - effector|.
//   while err > tolerance and iterations < max_iterations, and, in a restart, not stagnant
//   (every kProgressWindow iterations: err fell by at least kMinProgress of itself since the
//   last such check):
//     e    = aim - effector, clamped to length kErrorClamp reach (Buss: big jumps in stages);
//     z_k  = pull (anchor_k - q_k), pull = gain min(1, err / (kNullErrorScale reach))
//            (lambda_min / lambda)^2: free redundant motion stays near the warm start (the
//            previous frame's posture); the pull fades as the error does, so the null-space
//            motion's second-order error never keeps the solve from converging, and fades as
//            damping grows; with an elbow hint (settings.elbow) z_k = pull (anchor_k - q_k +
//            swivel_k), swivel = elbow_weight x the gradient of d . elbow over the reach
//            (elbow_gradient): the free motion also turns the elbow toward the hint;
//     y    = (J J^T + lambda^2 I)^-1 (e - J z) over the unfrozen columns (3x3, by the
//            adjugate);
//     dq_k = J_k . y + z_k  (= damped J^+ e + (I - J^+ J) z, without the n x n matrix);
//     a DOF on a bound of the box whose dq_k points outward is frozen for this iteration and y
//     is re-solved without its column (the set is rebuilt each iteration, so a DOF leaves its
//     bound as soon as the step points inside); dq is scaled so max |dq_k| <= max_step;
//     trial = clamp(q + dq) into the box; FK at the trial. If its error is smaller: accept (its
//     FK is the next iteration's), lambda = max(lambda kLambdaShrink, lambda_min). Else reject,
//     recompute the FK at q, lambda *= kLambdaGrow, and end this start once lambda > lambda_max
//     (no step reduces the error: a stationary point). Either way, end it once q is a
//     stationary point of the box (stationary_in_box: the projected gradient within
//     kIkStationarity reach err, the test of blocked_by_box without the hold), where no damping
//     would find a better posture: after a rejection the walk to lambda_max cost about six
//     iterations per stuck start, and after an accepted step a descent creeping along the box
//     toward it went on for more.
//   lambda starts each restart at lambda_min = kLambdaMin reach; lambda_max = kLambdaMax reach.
//   The warm start's begins where the previous frame's warm start last accepted a step, when that
//   frame did not converge (ClipState::warm_lambda): a limit-bound frame's step is accepted only
//   well above lambda_min (the box clamps the undamped step far off), and walking there again from
//   lambda_min cost each such frame about two rejected iterations.
// Statuses: see IkStatus in massreach/ik.hpp (blocked_by_box decides limit-bound).
#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <span>

#include <glm/geometric.hpp>
#include <glm/gtc/quaternion.hpp>
#include <glm/mat3x3.hpp>
#include <glm/mat4x4.hpp>
#include <glm/matrix.hpp>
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

inline constexpr double kOrientationClamp = 0.5;  // radians: orientation error per step, at most
// Every kProgressWindow iterations a restart whose error fell by less than kMinProgress of itself
// over the last kProgressWindow ends (`stagnant`): such restarts nearly never converge within the
// cap (README, "The virtual human and IK": iterations and frames converged with and without it).
// Not the warm start: its descent goes on to where the frame's status is decided (a limit-bound
// frame creeps along the box for many iterations to its stationary point), and cut there too, float
// and double agreed on the statuses of 98.3% of a hard job's frames (RightArm:RightHand, 5 DOFs, in
// the GPU test on chains of 2 to 15 DOFs) against 99.98%.
inline constexpr std::uint32_t kProgressWindow = 4;
inline constexpr double kMinProgress = 0.01;

// Whether a restart's descent, `step` iterations in, has stopped making progress; `checkpoint` is
// its error kProgressWindow iterations back (set at step 0 and at each check).
template <class T>
bool stagnant(std::uint32_t step, T error, T& checkpoint) {
  if (step == 0 || step % kProgressWindow != 0) return false;
  const bool slow = error > (T(1) - T(kMinProgress)) * checkpoint;
  checkpoint = error;
  return slow;
}

template <class T>
using Vec3 = glm::vec<3, T, glm::defaultp>;
template <class T>
using Mat3 = glm::mat<3, 3, T, glm::defaultp>;

// Turns the frame r by `angle` about its own axis `axis` (right-handed: only the other two columns
// change) and returns that axis, a column of the turned frame.
template <class T>
Vec3<T> turn(Mat3<T>& r, int axis, T angle) {
  const T c = std::cos(angle);
  const T s = std::sin(angle);
  const int i = (axis + 1) % 3;
  const int j = (axis + 2) % 3;
  const Vec3<T> ri = r[i];
  r[i] = c * ri + s * r[j];
  r[j] = c * r[j] - s * ri;
  return r[axis];
}

// Forward kinematics and the Jacobian in one pass, in the base frame (the first DOF's offset is
// from the base origin). Fills columns[k] = axis_k x (effector - joint_k) when columns is not
// empty; joints is scratch. With `axes` (and columns) also the rotation axes axis_k, the angular
// Jacobian's columns; with `rotation` the last frame's rotation. Returns the effector.
template <class T>
Vec3<T> forward(const ChainModel& chain, const T* q, Vec3<T>* columns, Vec3<T>* joints,
                Vec3<T>* axes = nullptr, Mat3<T>* rotation = nullptr) {
  Mat3<T> r(T(1));
  Vec3<T> t(T(0));
  const std::size_t n = chain.dofs.size();
  for (std::size_t k = 0; k < n; ++k) {
    const ChainDof& dof = chain.dofs[k];
    t += r * Vec3<T>(dof.offset);
    const Vec3<T> axis = turn(r, dof.axis, q[k]);
    if (columns != nullptr) {
      columns[k] = axis;
      joints[k] = t;
      if (axes != nullptr) axes[k] = axis;
    }
  }
  if (rotation != nullptr) *rotation = r;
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

// Solves A y = b for symmetric positive definite 6 x 6 A = [P Q; Q^T R] (3 x 3 blocks, y and b as
// position and orientation halves) by its Schur complement S = R - Q^T P^-1 Q: y_o = S^-1 (b_o -
// Q^T P^-1 b_p), y_p = P^-1 (b_p - Q y_o). Straight-line 3 x 3 algebra (no loops: lavapipe counts
// every loop iteration of an invocation against one limit): the orientation-aware solve's
// J J^T + lambda^2 I, whose blocks P and R are SPD with the damping.
template <class T>
void solve_spd6(const Mat3<T>& p, const Mat3<T>& q, const Mat3<T>& r, const Vec3<T>& bp,
                const Vec3<T>& bo, Vec3<T>& yp, Vec3<T>& yo) {
  const Mat3<T> p_inv = glm::inverse(p);
  const Mat3<T> qt = glm::transpose(q);
  const Mat3<T> schur = r - qt * p_inv * q;
  yo = glm::inverse(schur) * (bo - qt * (p_inv * bp));
  yp = p_inv * (bp - q * yo);
}

// The rotation vector (axis times angle, the angle in [0, pi]) of rotation matrix m.
template <class T>
Vec3<T> rotation_vector(const Mat3<T>& m) {
  glm::qua<T, glm::defaultp> q = glm::quat_cast(m);
  if (q.w < T(0)) q = -q;
  const Vec3<T> v(q.x, q.y, q.z);
  const T s = glm::length(v);
  if (s == T(0)) return Vec3<T>(T(0));
  return v * (T(2) * std::atan2(s, q.w) / s);
}

// What an orientation-aware frame adds: the goal rotation of the last frame in the base frame, the
// weight of the orientation rows (metres per radian) and the orientation tolerance.
template <class T>
struct OrientationGoal {
  Mat3<T> rotation;
  T weight;
  T tolerance;
};

// A posture's residual against the aim and the orientation goal.
template <class T>
struct PoseResidual {
  Vec3<T> position;     // aim - effector
  Vec3<T> orientation;  // rotation vector of goal R^T: the world-frame turn still to make
  T weighted;           // sqrt(|position|^2 + weight^2 |orientation|^2)
  bool converged;       // position within tolerance and orientation within its tolerance
};

template <class T>
PoseResidual<T> pose_residual(const Vec3<T>& aim, const OrientationGoal<T>& goal,
                              const Vec3<T>& effector, const Mat3<T>& rotation, T tolerance) {
  PoseResidual<T> r;
  r.position = aim - effector;
  r.orientation = rotation_vector(goal.rotation * glm::transpose(rotation));
  const T position = glm::length(r.position);
  const T angle = glm::length(r.orientation);
  r.weighted = std::sqrt(position * position + goal.weight * goal.weight * angle * angle);
  r.converged = position <= tolerance && angle <= goal.tolerance;
  return r;
}

inline void check_pose(const ChainModel& chain, std::size_t q_size) {
  if (chain.dofs.empty() || chain.dofs.size() > kMaxChainDofs) {
    throw Error("IK chain must have 1 to 16 DOFs");
  }
  if (q_size != chain.dofs.size()) {
    throw Error("IK joint vector size differs from the chain's DOF count");
  }
}

// A frame's feasible set: the joint limits, narrowed to the velocity bound around the previous
// posture after a clip's first frame.
template <class T>
struct Box {
  std::array<T, kMaxChainDofs> lower{}, upper{};
};

// Fixed start `seed` (0 .. kIkSeedStarts - 1) of DOF k: spread over the box by integer arithmetic,
// so float and double (and the shader) start from the same postures.
template <class T>
T seed_start(std::uint32_t seed, std::size_t k, T lower, T upper) {
  const T level = T((5u * seed + 3u * static_cast<std::uint32_t>(k) + 1u) % 8u) + T(0.5);
  return lower + level * T(0.125) * (upper - lower);
}

// The elbow hint's term at q: swivel_k = weight d . (axis_k x (elbow - joint_k)) / reach for
// the DOFs before the elbow, 0 from it on, with d the hint's direction or the unit vector from the
// elbow toward its point: the gradient of d . elbow, the elbow's motion along d. FK up to the
// elbow, by forward()'s turns.
template <class T>
void elbow_gradient(const ChainModel& chain, const ElbowHint& hint, T weight, const T* q, T reach,
                    std::array<T, kMaxChainDofs>& swivel) {
  std::array<Vec3<T>, kMaxChainDofs> axes, joints;
  Mat3<T> r(T(1));
  Vec3<T> t(T(0));
  for (std::uint32_t k = 0; k <= hint.dof; ++k) {
    const ChainDof& dof = chain.dofs[k];
    t += r * Vec3<T>(dof.offset);
    if (k == hint.dof) break;
    axes[k] = turn(r, dof.axis, q[k]);
    joints[k] = t;
  }
  Vec3<T> d(hint.value);
  if (hint.kind == ElbowHint::Kind::Point) {
    const Vec3<T> to_point = d - t;
    const T distance = glm::length(to_point);
    d = distance > T(0) ? to_point / distance : Vec3<T>(T(0));
  }
  swivel.fill(T(0));
  for (std::uint32_t k = 0; k < hint.dof; ++k) {
    swivel[k] = weight * glm::dot(d, glm::cross(axes[k], t - joints[k])) / reach;
  }
}

// The objective's projected gradient over the box at q (`gradient` its gradient): whether every
// component is within `threshold`, a DOF on a bound counting only the part that points inward.
template <class T>
bool stationary_in_box(std::size_t n, const Box<T>& box, const T* q, const T* gradient,
                       T threshold) {
  for (std::size_t k = 0; k < n; ++k) {
    T projected = gradient[k];
    if (q[k] <= box.lower[k]) projected = std::min(projected, T(0));
    if (q[k] >= box.upper[k]) projected = std::max(projected, T(0));
    if (std::abs(projected) > threshold) return false;
  }
  return true;
}

// Whether the box holds q at a stationary point: stationary_in_box, and some DOF on a bound with
// the gradient pushing it outward by more than `threshold`.
template <class T>
bool held_by_box(std::size_t n, const Box<T>& box, const T* q, const T* gradient, T threshold) {
  if (!stationary_in_box(n, box, q, gradient, threshold)) return false;
  for (std::size_t k = 0; k < n; ++k) {
    if ((q[k] <= box.lower[k] && gradient[k] > threshold) ||
        (q[k] >= box.upper[k] && gradient[k] < -threshold)) {
      return true;
    }
  }
  return false;
}

// The gradient of |residual|^2 / 2 (residual = aim - effector, columns at q) into `gradient`;
// returns the stationarity threshold, kIkStationarity reach |residual|.
template <class T>
T position_gradient(std::size_t n, const Vec3<T>* columns, const Vec3<T>& residual, T reach,
                    T* gradient) {
  for (std::size_t k = 0; k < n; ++k) gradient[k] = -glm::dot(columns[k], residual);
  return T(kIkStationarity) * reach * glm::length(residual);
}

// The same on the weighted residual of an orientation-aware frame: the gradient of
// (|e_p|^2 + w^2 |e_o|^2) / 2 is -(column_k . e_p + w^2 axis_k . e_o).
template <class T>
T pose_gradient(std::size_t n, const Vec3<T>* columns, const Vec3<T>* axes,
                const PoseResidual<T>& residual, T weight, T reach, T* gradient) {
  for (std::size_t k = 0; k < n; ++k) {
    gradient[k] = -(glm::dot(columns[k], residual.position) +
                    weight * weight * glm::dot(axes[k], residual.orientation));
  }
  return T(kIkStationarity) * reach * residual.weighted;
}

// IkStatus::LimitBound's test at q (effector and columns at q): the projected gradient of
// |aim - effector|^2 / 2 over the box is ~0 and some DOF is held on a bound by a positive
// multiplier.
template <class T>
bool blocked_by_box(std::size_t n, const Box<T>& box, const T* q, const Vec3<T>* columns,
                    const Vec3<T>& residual, T reach) {
  std::array<T, kMaxChainDofs> gradient{};
  const T threshold = position_gradient(n, columns, residual, reach, gradient.data());
  return held_by_box(n, box, q, gradient.data(), threshold);
}

// The same on the weighted residual of an orientation-aware frame.
template <class T>
bool pose_blocked_by_box(std::size_t n, const Box<T>& box, const T* q, const Vec3<T>* columns,
                         const Vec3<T>* axes, const PoseResidual<T>& residual, T weight, T reach) {
  std::array<T, kMaxChainDofs> gradient{};
  const T threshold = pose_gradient(n, columns, axes, residual, weight, reach, gradient.data());
  return held_by_box(n, box, q, gradient.data(), threshold);
}

// Damped least squares from q, inside the box, with effector and columns at q; on return they are
// at the best posture found; a restart (not the warm start) also ends once stagnant. `warm_lambda`
// is the lambda to begin with, and on return the lambda of the last accepted step (unchanged if
// none was). Returns the error |aim - effector| and counts the iterations.
template <class T>
T descend(const ChainModel& chain, const IkSettings& settings, const Vec3<T>& aim,
          const Box<T>& box, const std::array<T, kMaxChainDofs>& anchor, T reach, T* q,
          Vec3<T>& effector, Vec3<T>* columns, Vec3<T>* joints, bool restart, T& warm_lambda,
          std::uint32_t& iterations) {
  const std::size_t n = chain.dofs.size();
  const T tolerance = T(settings.tolerance);
  const T max_step = T(settings.max_step);
  const T lambda_min = T(kLambdaMin) * reach;
  const T lambda_max = T(kLambdaMax) * reach;
  const T error_clamp = T(kErrorClamp) * reach;
  const T null_scale = T(kNullErrorScale) * reach;

  // steps: each DOF's step in the freeze loop's last pass (as in ik_position_trial).
  std::array<T, kMaxChainDofs> dq{}, steps{}, trial{}, swivel{};
  const bool hinted = settings.elbow.kind != ElbowHint::Kind::None;
  T error = glm::length(aim - effector);
  T lambda = warm_lambda;
  T checkpoint = error;
  for (std::uint32_t step = 0; error > tolerance && step < settings.max_iterations; ++step) {
    if (restart && stagnant(step, error, checkpoint)) break;
    ++iterations;
    Vec3<T> e = aim - effector;
    if (error > error_clamp) e *= error_clamp / error;
    const T damping = lambda_min / lambda;
    const T pull =
        T(settings.null_space_gain) * std::min(T(1), error / null_scale) * damping * damping;
    if (hinted) elbow_gradient(chain, settings.elbow, T(settings.elbow_weight), q, reach, swivel);

    // The pull's dq is the same in every pass of the freeze loop (as in ik_position_trial).
    for (std::size_t k = 0; k < n; ++k) {
      const T free_motion = anchor[k] - q[k];
      dq[k] = pull * (hinted ? free_motion + swivel[k] : free_motion);
    }
    std::uint32_t frozen = 0;  // bit k: DOF k sits on a bound and this iteration's step pushes out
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
        rhs -= jk * dq[k];
      }
      y = solve_spd3(a, rhs);
      std::uint32_t newly_frozen = 0;
      for (std::size_t k = 0; k < n; ++k) {
        if ((frozen >> k) & 1u) continue;
        steps[k] = glm::dot(columns[k], y) + dq[k];
        if ((q[k] <= box.lower[k] && steps[k] < T(0)) ||
            (q[k] >= box.upper[k] && steps[k] > T(0))) {
          newly_frozen |= 1u << k;
        }
      }
      if (newly_frozen == 0) break;
      frozen |= newly_frozen;
    }

    T largest = T(0);
    for (std::size_t k = 0; k < n; ++k) {
      dq[k] = ((frozen >> k) & 1u) ? T(0) : steps[k];
      largest = std::max(largest, std::abs(dq[k]));
    }
    const T scale = largest > max_step ? max_step / largest : T(1);
    for (std::size_t k = 0; k < n; ++k) {
      trial[k] = std::clamp(q[k] + scale * dq[k], box.lower[k], box.upper[k]);
    }

    const Vec3<T> trial_effector = forward(chain, trial.data(), columns, joints);
    const T trial_error = glm::length(aim - trial_effector);
    const bool accepted = trial_error < error;
    if (accepted) {
      std::copy_n(trial.begin(), n, q);
      effector = trial_effector;
      error = trial_error;
      warm_lambda = lambda;
      lambda = std::max(lambda * T(kLambdaShrink), lambda_min);
    } else {
      // The trial's FK overwrote the Jacobian; rejections are rare on smooth input.
      forward(chain, q, columns, joints);
      lambda *= T(kLambdaGrow);
      // No step reduces the error even this short: a stationary point (or rounding's floor).
      if (lambda > lambda_max) break;
    }
    // At a stationary point of the box no damping finds a better posture: the walk ends here,
    // after a rejected step or an accepted one (a descent creeping along the box toward it) from
    // the second on: most frames of a smooth reach converge by then, and the test after the first
    // cost the friendly job 2-3%.
    if (error > tolerance && (!accepted || step >= 1)) {
      std::array<T, kMaxChainDofs> gradient{};
      const T threshold = position_gradient(n, columns, aim - effector, reach, gradient.data());
      if (stationary_in_box(n, box, q, gradient.data(), threshold)) break;
    }
  }
  return error;
}

// The orientation-aware descent: as descend, with 6 rows, the position error's (clamped as there)
// and the orientation error's rotation vector e_o (clamped to kOrientationClamp) times the weight
// w, whose Jacobian rows are w axis_k (a world-frame turn about axis_k turns the last frame by as
// much). J J^T + lambda^2 I is 6 x 6 (solve_spd6). Errors, acceptance and the pull use the weighted
// residual; the loop ends when the pose converges (PoseResidual::converged), at lambda_max, or (a
// restart) once stagnant: it keeps the damping walk (with descend's stationary cut, the float
// solve's agreement with this one fell to 47 of 5019 residuals worse on a hard job, near verify's
// 1%). effector, rotation, columns and axes are at q on entry and at the best posture on return.
// Returns the weighted residual; `converged` says whether it converged.
template <class T>
T descend_pose(const ChainModel& chain, const IkSettings& settings, const Vec3<T>& aim,
               const OrientationGoal<T>& goal, const Box<T>& box,
               const std::array<T, kMaxChainDofs>& anchor, T reach, T* q, Vec3<T>& effector,
               Mat3<T>& rotation, Vec3<T>* columns, Vec3<T>* axes, Vec3<T>* joints, bool restart,
               std::uint32_t& iterations, bool& converged) {
  const std::size_t n = chain.dofs.size();
  const T tolerance = T(settings.tolerance);
  const T max_step = T(settings.max_step);
  const T lambda_min = T(kLambdaMin) * reach;
  const T lambda_max = T(kLambdaMax) * reach;
  const T error_clamp = T(kErrorClamp) * reach;
  const T null_scale = T(kNullErrorScale) * reach;
  const T w = goal.weight;

  std::array<T, kMaxChainDofs> dq{}, trial{}, swivel{};
  const bool hinted = settings.elbow.kind != ElbowHint::Kind::None;
  PoseResidual<T> residual = pose_residual(aim, goal, effector, rotation, tolerance);
  T lambda = lambda_min;
  T checkpoint = residual.weighted;
  for (std::uint32_t step = 0; !residual.converged && step < settings.max_iterations; ++step) {
    if (restart && stagnant(step, residual.weighted, checkpoint)) break;
    ++iterations;
    Vec3<T> ep = residual.position;
    const T position_error = glm::length(ep);
    if (position_error > error_clamp) ep *= error_clamp / position_error;
    Vec3<T> eo = residual.orientation;
    const T angle = glm::length(eo);
    if (angle > T(kOrientationClamp)) eo *= T(kOrientationClamp) / angle;
    eo *= w;
    const T damping = lambda_min / lambda;
    const T pull = T(settings.null_space_gain) * std::min(T(1), residual.weighted / null_scale) *
                   damping * damping;
    if (hinted) elbow_gradient(chain, settings.elbow, T(settings.elbow_weight), q, reach, swivel);

    std::uint32_t frozen = 0;  // bit k: DOF k sits on a bound and this iteration's step pushes out
    Vec3<T> yp, yo;
    for (;;) {
      // J J^T + lambda^2 I by blocks: position rows P, their cross terms Q, orientation rows R.
      Mat3<T> p_block(lambda * lambda), q_block(T(0)), r_block(lambda * lambda);
      Vec3<T> bp = ep, bo = eo;
      for (std::size_t k = 0; k < n; ++k) {
        if ((frozen >> k) & 1u) continue;
        const Vec3<T> wa = w * axes[k];
        p_block += glm::outerProduct(columns[k], columns[k]);
        q_block += glm::outerProduct(columns[k], wa);
        r_block += glm::outerProduct(wa, wa);
        const T free_motion = anchor[k] - q[k];
        dq[k] = pull * (hinted ? free_motion + swivel[k] : free_motion);
        bp -= columns[k] * dq[k];
        bo -= wa * dq[k];
      }
      solve_spd6(p_block, q_block, r_block, bp, bo, yp, yo);
      std::uint32_t newly_frozen = 0;
      for (std::size_t k = 0; k < n; ++k) {
        if ((frozen >> k) & 1u) continue;
        const T step_k = glm::dot(columns[k], yp) + w * glm::dot(axes[k], yo) + dq[k];
        if ((q[k] <= box.lower[k] && step_k < T(0)) || (q[k] >= box.upper[k] && step_k > T(0))) {
          newly_frozen |= 1u << k;
        }
      }
      if (newly_frozen == 0) break;
      frozen |= newly_frozen;
    }

    T largest = T(0);
    for (std::size_t k = 0; k < n; ++k) {
      dq[k] = ((frozen >> k) & 1u) ? T(0)
                                   : glm::dot(columns[k], yp) + w * glm::dot(axes[k], yo) + dq[k];
      largest = std::max(largest, std::abs(dq[k]));
    }
    const T scale = largest > max_step ? max_step / largest : T(1);
    for (std::size_t k = 0; k < n; ++k) {
      trial[k] = std::clamp(q[k] + scale * dq[k], box.lower[k], box.upper[k]);
    }

    Mat3<T> trial_rotation;
    const Vec3<T> trial_effector =
        forward(chain, trial.data(), columns, joints, axes, &trial_rotation);
    const PoseResidual<T> trial_residual =
        pose_residual(aim, goal, trial_effector, trial_rotation, tolerance);
    if (trial_residual.weighted < residual.weighted) {
      std::copy_n(trial.begin(), n, q);
      effector = trial_effector;
      rotation = trial_rotation;
      residual = trial_residual;
      lambda = std::max(lambda * T(kLambdaShrink), lambda_min);
    } else {
      forward(chain, q, columns, joints, axes, &rotation);
      lambda *= T(kLambdaGrow);
      if (lambda > lambda_max) break;
    }
  }
  converged = residual.converged;
  return residual.weighted;
}

// The local solve search() runs from each start, at() putting the FK state at q: the
// position-only descent (the warm start's begins at `warm_lambda`, at least lambda_min, and leaves
// there the lambda of its last accepted step; a restart's begins at lambda_min) ...
template <class T>
struct PositionDescent {
  const ChainModel& chain;
  const IkSettings& settings;
  const Vec3<T>& aim;
  const Box<T>& box;
  const std::array<T, kMaxChainDofs>& anchor;
  T reach;
  Vec3<T>& effector;
  Vec3<T>* columns;
  Vec3<T>* joints;
  T warm_lambda;

  void at(const T* q) { effector = forward(chain, q, columns, joints); }
  T run(T* q, bool restart, std::uint32_t& iterations, bool& converged) {
    const T lambda_min = T(kLambdaMin) * reach;
    T lambda = restart ? lambda_min : std::max(warm_lambda, lambda_min);
    const T error = descend(chain, settings, aim, box, anchor, reach, q, effector, columns, joints,
                            restart, lambda, iterations);
    if (!restart) warm_lambda = lambda;
    converged = error <= T(settings.tolerance);
    return error;
  }
};

// ... and the orientation-aware one.
template <class T>
struct PoseDescent {
  const ChainModel& chain;
  const IkSettings& settings;
  const Vec3<T>& aim;
  const OrientationGoal<T>& goal;
  const Box<T>& box;
  const std::array<T, kMaxChainDofs>& anchor;
  T reach;
  Vec3<T>& effector;
  Mat3<T>& rotation;
  Vec3<T>* columns;
  Vec3<T>* axes;
  Vec3<T>* joints;

  void at(const T* q) { effector = forward(chain, q, columns, joints, axes, &rotation); }
  T run(T* q, bool restart, std::uint32_t& iterations, bool& converged) {
    return descend_pose(chain, settings, aim, goal, box, anchor, reach, q, effector, rotation,
                        columns, axes, joints, restart, iterations, converged);
  }
};

// Runs the descent from each of the first `starts` starts in order, the anchor (the warm start),
// the rest posture, the seeds, each clamped into the box, until one converges; the restarts (all
// but the first) only when `retry` and while restart_budget, the iterations restarts may still
// spend, is not used up (each takes max_iterations from it). Leaves the best posture in q (the
// smallest error, the earliest on ties within kIkTieRelative), with the descent's FK state at it;
// returns its error and sets `converged` to whether it converged.
template <class T, class Descent>
T search(const ChainModel& chain, const IkSettings& settings, const Box<T>& box,
         const std::array<T, kMaxChainDofs>& anchor, bool retry, std::uint32_t starts, T* q,
         Descent& descent, std::uint32_t& iterations, std::uint32_t& restart_budget,
         bool& converged) {
  const std::size_t n = chain.dofs.size();
  std::array<T, kMaxChainDofs> best{};
  T best_error = T(0);
  bool best_converged = false;
  bool last_is_best = true;
  for (std::uint32_t start = 0; start < starts; ++start) {
    if (start > 0 && (!retry || restart_budget == 0)) break;
    for (std::size_t k = 0; k < n; ++k) {
      const T value = start == 0   ? anchor[k]
                      : start == 1 ? T(chain.dofs[k].rest)
                                   : seed_start(start - 2, k, box.lower[k], box.upper[k]);
      q[k] = std::clamp(value, box.lower[k], box.upper[k]);
    }
    // The rest posture where start 0 began (a clip's first frame starts at rest) would repeat its
    // descent exactly, and lose the tie: charged as run, not run.
    bool repeats = start == 1;
    for (std::size_t k = 0; k < n && repeats; ++k) {
      repeats = q[k] == std::clamp(anchor[k], box.lower[k], box.upper[k]);
    }
    if (start > 0) restart_budget -= std::min(restart_budget, settings.max_iterations);
    if (repeats) {
      last_is_best = false;
      continue;
    }
    descent.at(q);
    bool start_converged = false;
    const T error = descent.run(q, start > 0, iterations, start_converged);
    last_is_best = start == 0 || error < best_error * (T(1) - T(kIkTieRelative));
    if (last_is_best) {
      best_error = error;
      best_converged = start_converged;
      std::copy_n(q, n, best.begin());
    }
    if (best_converged) break;
  }
  if (!last_is_best) {
    std::copy_n(best.begin(), n, q);
    descent.at(q);
  }
  converged = best_converged;
  return best_error;
}

// What a clip's solve carries from frame to frame besides the posture. Its restarts: the
// iterations they may still take, and the target of the last frame whose restarts all failed (a
// target that close to it shares its fate: the arm is held in the same corner, and restarts spent
// there would leave no budget for the frames further on). And the lambda the next frame's
// position-only warm start begins at: 0 (lambda_min) after a converged frame, else the lambda of
// the frame's warm start's last accepted step.
struct ClipState {
  std::uint32_t budget = kIkRestartBudget;
  bool has_failed = false;
  glm::dvec3 failed_target{0.0};
  double warm_lambda = 0.0;

  bool allows(const glm::dvec3& target, double reach) const {
    return !has_failed || glm::length(target - failed_target) > kIkRetryTravel * reach;
  }
};

// One frame. With a target orientation and settings.orientation_weight > 0 (axes then holds
// the angular columns' scratch), orientation-aware; else the position-only solve.
template <class T>
FrameSolve solve(const ChainModel& chain, const IkSettings& settings, const glm::dmat4& base,
                 const glm::dvec3& target, std::span<T> q, T step_time, ClipState& clip,
                 Vec3<T>* columns, Vec3<T>* joints, const glm::dquat* target_orientation = nullptr,
                 Vec3<T>* axes = nullptr) {
  check_pose(chain, q.size());
  const std::size_t n = chain.dofs.size();
  const bool oriented = settings.orientation_weight > 0.0 && target_orientation != nullptr;
  if (oriented && axes == nullptr) throw Error("orientation-aware IK needs the axes' scratch");
  if (settings.elbow.kind != ElbowHint::Kind::None &&
      (settings.elbow.dof == 0 || settings.elbow.dof >= n)) {
    throw Error("IK elbow hint: the elbow DOF must lie inside the chain, after its first DOF");
  }

  const glm::dmat3 base_rotation(base);
  const Vec3<T> goal(in_base_frame(base, target));
  const T reach = T(chain_reach(chain));
  const T tolerance = T(settings.tolerance);

  const Vec3<T> pivot(chain.dofs[0].offset);
  const Vec3<T> to_goal = goal - pivot;
  const T distance = glm::length(to_goal);
  const T aim_radius = (T(1) - T(kReachMargin)) * reach;
  const bool beyond = distance > aim_radius;
  const Vec3<T> aim = beyond ? pivot + to_goal * (aim_radius / distance) : goal;

  Box<T> box;
  std::array<T, kMaxChainDofs> anchor{};
  for (std::size_t k = 0; k < n; ++k) {
    const ChainDof& dof = chain.dofs[k];
    box.lower[k] = T(dof.lower);
    box.upper[k] = T(dof.upper);
    q[k] = std::clamp(q[k], box.lower[k], box.upper[k]);
    if (step_time > T(0)) {
      const T travel = T(dof.max_velocity) * step_time;
      box.lower[k] = std::max(box.lower[k], q[k] - travel);
      box.upper[k] = std::min(box.upper[k], q[k] + travel);
    }
    anchor[k] = q[k];
  }

  Vec3<T> effector;
  std::uint32_t iterations = 0;
  bool converged = false;
  bool held = false;
  // Beyond the aim radius the status is settled, and the warm start stretches the arm.
  const bool retry = !beyond && clip.allows(target, double(reach));
  const std::uint32_t starts = step_time > T(0) && settings.repairs > 0
                                   ? 2
                                   : 2 + (oriented ? kIkSeedStarts : kIkPositionSeedStarts);
  FrameSolve result;
  if (!oriented) {
    PositionDescent<T> descent{chain, settings, aim,     box,    anchor,
                               reach, effector, columns, joints, T(clip.warm_lambda)};
    search(chain, settings, box, anchor, retry, starts, q.data(), descent, iterations, clip.budget,
           converged);
    clip.warm_lambda = converged ? 0.0 : double(descent.warm_lambda);
    held =
        !beyond && !converged && blocked_by_box(n, box, q.data(), columns, aim - effector, reach);
  } else {
    // The goal of the last frame's rotation, in the base frame.
    const OrientationGoal<T> orientation{
        Mat3<T>(glm::transpose(base_rotation) * glm::mat3_cast(*target_orientation)),
        T(settings.orientation_weight), T(settings.orientation_tolerance)};
    Mat3<T> rotation(T(1));
    PoseDescent<T> descent{chain, settings, aim,      orientation, box,  anchor,
                           reach, effector, rotation, columns,     axes, joints};
    search(chain, settings, box, anchor, retry, starts, q.data(), descent, iterations, clip.budget,
           converged);
    const PoseResidual<T> residual = pose_residual(aim, orientation, effector, rotation, tolerance);
    result.orientation_error = double(glm::length(residual.orientation));
    held =
        !beyond && !converged &&
        pose_blocked_by_box(n, box, q.data(), columns, axes, residual, orientation.weight, reach);
  }
  if (retry && !converged) {
    clip.has_failed = true;
    clip.failed_target = target;
  }
  result.error = double(glm::length(goal - effector));
  result.iterations = iterations;
  if (beyond) {
    result.status = IkStatus::Unreachable;
  } else if (converged) {
    result.status = IkStatus::Converged;
  } else if (held) {
    result.status = IkStatus::LimitBound;
  } else {
    result.status = IkStatus::IterationCap;
  }
  return result;
}

}  // namespace massreach::detail
