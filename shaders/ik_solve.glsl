// Damped-least-squares IK for one frame, in float: the mirror of massreach::detail::solve
// (host/cpu/ik_solver.hpp, which documents the algorithm). Same constants, same order of steps;
// keep the two in step.
//
// Contract:
//   Before including, #include "layout.h" and #define IK_CHAIN to an expression naming the
//   IkChainGpu to solve (e.g. a member of a readonly buffer or uniform block). Optionally #define
//   IK_DOFS to the chain's exact DOF count, a constant or specialization constant: the loops over
//   the DOFs then have a compile-time trip count, unroll, and keep the per-DOF arrays in
//   registers. Without it IK_MAX_DOFS = MASSREACH_MAX_CHAIN_DOFS and the count is read from
//   IK_CHAIN.dof_count. Optionally #define IK_AXES to the chain's axes as a constant, 2 bits per
//   DOF from bit 0, in place of the ones in IK_CHAIN.dofs[k].offset_axis.w, and IK_OFFSETS to the
//   DOFs whose offsets are not zero as a constant (bit k for DOF k): the FK skips the others'.
//
//   Optionally #define IK_HINTED to a constant or specialization constant bool, whether the chain
//   has an elbow hint (IK_CHAIN.elbow_kind != 0, read per iteration without it): false compiles
//   the solve without the hint's code, which lavapipe would otherwise run under an empty mask.
//
//   The caller runs the loops itself from the pieces (ik.comp steps each lane's own frame): per
//   iteration of a start's descent, ik_pose_descending (whether to take another) and a trial
//   step, then ik_forward_pose and a residual at the trial and the acceptance; the starts by
//   ik_start_value (ik.comp keeps the starts' bookkeeping); the status by a box test.
//   Position-only: ik_position_trial, ik_position_residual and ik_blocked_by_box, and a
//   stationary point of the box after a rejected step or an accepted one from the second on ends
//   the start (ik_position_gradient, ik_stationary_in_box).
//   Orientation-aware (IK_CHAIN.orientation_weight > 0; the orientation branch of
//   massreach::detail::solve): ik_pose_trial, ik_pose_residual and ik_pose_blocked_by_box. The
//   caller picks by a specialization constant at each call: a branch on it inside the pose pieces
//   (an early return) cost the orientation-aware kernel about 8% on lavapipe.
#ifndef MASSREACH_IK_SOLVE_GLSL
#define MASSREACH_IK_SOLVE_GLSL

#ifndef IK_CHAIN
#error "define IK_CHAIN to the IkChainGpu to solve before including ik_solve.glsl"
#endif
#ifdef IK_DOFS
#define IK_MAX_DOFS IK_DOFS
#define IK_DOF_COUNT IK_DOFS
#else
#define IK_MAX_DOFS MASSREACH_MAX_CHAIN_DOFS
#define IK_DOF_COUNT IK_CHAIN.dof_count
#endif
#ifndef IK_HINTED
#define IK_HINTED (IK_CHAIN.elbow_kind != 0u)
#endif

const uint IK_CONVERGED = 0u;
const uint IK_ITERATION_CAP = 1u;
const uint IK_UNREACHABLE = 2u;
const uint IK_LIMIT_BOUND = 3u;

// As in ik_solver.hpp, relative to the chain's reach.
const float IK_REACH_MARGIN = 1e-4;
const float IK_LAMBDA_MIN = 5e-3;
const float IK_LAMBDA_MAX = 10.0;
const float IK_LAMBDA_GROW = 4.0;
const float IK_LAMBDA_SHRINK = 0.5;
const float IK_ERROR_CLAMP = 0.25;
const float IK_NULL_ERROR_SCALE = 0.02;
const float IK_ORIENTATION_CLAMP = 0.5;
const uint IK_PROGRESS_WINDOW = 4u;
const float IK_MIN_PROGRESS = 0.01;
// As in massreach/ik.hpp.
const float IK_STATIONARITY = 3e-3;
const uint IK_SEED_STARTS = 4u;
const uint IK_POSITION_SEED_STARTS = 3u;
const uint IK_RESTART_BUDGET = 2048u;
const float IK_TIE_RELATIVE = 1e-3;
const float IK_RETRY_TRAVEL = 0.05;

// Float min, max and clamp as a compare and a select: llvmpipe 22.3 builds min and max of 512-bit
// vectors from two 256-bit halves and a NaN fix-up, about 8 instructions for one (bench_ik per CPU
// second: friendly 1.04x, hard 1.04x; the same bytes). A NaN `a` or `x` gives the other operand,
// as the builtins did.
float ik_min(float a, float b) {
  return a < b ? a : b;
}
float ik_max(float a, float b) {
  return a > b ? a : b;
}
float ik_clamp(float x, float lower, float upper) {
  return ik_min(ik_max(x, lower), upper);
}
// The largest of four running maxima (ik_stationary_in_box).
float ik_max_of(vec4 maxima) {
  return ik_max(ik_max(maxima.x, maxima.y), ik_max(maxima.z, maxima.w));
}

// DOF k's rotation axis, 0 to 2 (local x, y, z).
uint ik_axis(uint k) {
#ifdef IK_AXES
  return (IK_AXES >> (2u * k)) & 3u;
#else
  return uint(IK_CHAIN.dofs[k].offset_axis.w);
#endif
}

// Whether DOF k's offset may be nonzero (IK_OFFSETS): a zero one adds nothing to the FK.
bool ik_has_offset(uint k) {
#ifdef IK_OFFSETS
  return ((IK_OFFSETS >> k) & 1u) != 0u;
#else
  return true;
#endif
}

// (sin x, cos x) for |x| up to a few thousand radians: one reduction by pi/2 (pi/2 in three parts,
// the first two exact in their products with the quadrant's number) and polynomials in r^2 on
// [-pi/4, pi/4], near-minimax fits of the relative error made for this kernel; within 1.6 ulp of
// the true values over |x| <= 7. Lavapipe's sin and cos each reduce the angle and evaluate both
// polynomials: the pair from one reduction measured 1.11x on bench_ik's friendly job and 1.09x on
// the hard one per CPU second (3 pairs), and, once min and max were selects (ik_min), 1.09x on
// friendly-orientation.
vec2 ik_sin_cos(float x) {
  float k = roundEven(x * 0.63661977);
  float r = ((x - k * 1.5703125) - k * 4.8375129699707031e-4) - k * 7.5497899548918822e-8;
  float z = r * r;
  float s = r + r * z * (-0.16666664 + z * (0.008332741 + z * -0.00019587085));
  float c = 1.0 - 0.5 * z + z * z * (0.041666664 + z * (-0.0013888298 + z * 2.454729e-05));
  uint quadrant = uint(int(k)) & 3u;
  vec2 sin_cos = (quadrant & 1u) != 0u ? vec2(c, -s) : vec2(s, c);
  return quadrant >= 2u ? -sin_cos : sin_cos;
}

// turn in C++: turns the frame r by `angle` about its own axis `axis` (right-handed: only the
// other two columns change) and returns that axis. Branches on the axis are uniform (one chain per
// dispatch) and keep the column indices constant.
vec3 ik_turn(inout mat3 r, uint axis, float angle) {
  vec2 sin_cos = ik_sin_cos(angle);
  float c = sin_cos.y;
  float s = sin_cos.x;
  if (axis == 0u) {
    vec3 ri = r[1];
    r[1] = c * ri + s * r[2];
    r[2] = c * r[2] - s * ri;
    return r[0];
  } else if (axis == 1u) {
    vec3 ri = r[2];
    r[2] = c * ri + s * r[0];
    r[0] = c * r[0] - s * ri;
    return r[1];
  }
  vec3 ri = r[0];
  r[0] = c * ri + s * r[1];
  r[1] = c * r[1] - s * ri;
  return r[2];
}

// Forward kinematics and the Jacobian in one pass, in the base frame. Returns the effector;
// columns[k] = axis_k x (effector - joint_k), axes[k] = axis_k (the angular Jacobian's columns),
// rotation = the last frame's rotation.
vec3 ik_forward_pose(float q[IK_MAX_DOFS], out vec3 columns[IK_MAX_DOFS],
                     out vec3 axes[IK_MAX_DOFS], out mat3 rotation) {
  vec3 joints[IK_MAX_DOFS];
  mat3 r = mat3(1.0);
  vec3 t = vec3(0.0);
  uint n = IK_DOF_COUNT;
  for (uint k = 0u; k < n; ++k) {
    if (ik_has_offset(k)) t += r * IK_CHAIN.dofs[k].offset_axis.xyz;
    columns[k] = ik_turn(r, ik_axis(k), q[k]);
    joints[k] = t;
    axes[k] = columns[k];
  }
  rotation = r;
  vec3 effector = t + r * IK_CHAIN.effector_offset.xyz;
  for (uint k = 0u; k < n; ++k) columns[k] = cross(columns[k], effector - joints[k]);
  return effector;
}

// Solves A y = b for symmetric positive definite A (upper triangle a00 a01 a02 a11 a12 a22) by
// the adjugate: y = adj(A) b / det(A). One division and short dependency chains, where a Cholesky
// factorisation chained 3 square roots and 9 divisions through every step (on lavapipe the
// kernel's hottest spot).
vec3 ik_solve_spd3(float a00, float a01, float a02, float a11, float a12, float a22, vec3 b) {
  float c00 = a11 * a22 - a12 * a12;
  float c01 = a02 * a12 - a01 * a22;
  float c02 = a01 * a12 - a02 * a11;
  float c11 = a00 * a22 - a02 * a02;
  float c12 = a01 * a02 - a00 * a12;
  float c22 = a00 * a11 - a01 * a01;
  float det = a00 * c00 + a01 * c01 + a02 * c02;
  return vec3(c00 * b.x + c01 * b.y + c02 * b.z, c01 * b.x + c11 * b.y + c12 * b.z,
              c02 * b.x + c12 * b.y + c22 * b.z) /
         det;
}

// Fixed start `seed` of DOF k, spread over the box by integer arithmetic (seed_start in C++).
float ik_seed_start(uint seed, uint k, float lower, float upper) {
  float level = float((5u * seed + 3u * k + 1u) % 8u) + 0.5;
  return lower + level * 0.125 * (upper - lower);
}

// DOF k of start `start` (1: the rest posture, 2..: the seeds), clamped into [lower, upper].
float ik_start_value(uint start, uint k, float lower, float upper) {
  float value =
      start == 1u ? IK_CHAIN.dofs[k].limits_rest.z : ik_seed_start(start - 2u, k, lower, upper);
  return ik_clamp(value, lower, upper);
}

// The elbow hint's term at q (elbow_gradient in C++): swivel[k] = weight d . (axis_k x
// (elbow - joint_k)) / reach before the elbow DOF, 0 from it on; d the hint's direction, or the
// unit vector from the elbow toward its point. FK up to the elbow, by ik_forward's turns.
void ik_elbow_gradient(float q[IK_MAX_DOFS], out float swivel[IK_MAX_DOFS]) {
  uint n = IK_DOF_COUNT;
  uint elbow = IK_CHAIN.elbow_dof;
  float weight = IK_CHAIN.elbow_hint.w;
  vec3 axes[IK_MAX_DOFS];
  vec3 joints[IK_MAX_DOFS];
  mat3 r = mat3(1.0);
  vec3 t = vec3(0.0);
  for (uint k = 0u; k < n; ++k) {
    if (ik_has_offset(k)) t += r * IK_CHAIN.dofs[k].offset_axis.xyz;
    if (k == elbow) break;
    axes[k] = ik_turn(r, ik_axis(k), q[k]);
    joints[k] = t;
  }
  vec3 d = IK_CHAIN.elbow_hint.xyz;
  if (IK_CHAIN.elbow_kind == 2u) {
    vec3 to_point = d - t;
    float distance = length(to_point);
    d = distance > 0.0 ? to_point / distance : vec3(0.0);
  }
  for (uint k = 0u; k < n; ++k) {
    swivel[k] = k < elbow ? weight * dot(d, cross(axes[k], t - joints[k])) / IK_CHAIN.reach : 0.0;
  }
}

// The objective's projected gradient over the box at q (stationary_in_box in C++): whether every
// component of `gradient` is within `threshold`, a DOF on a bound counting only its inward part.
// Without an early return: lavapipe ran each DOF's return as a masked branch, and the
// orientation-aware kernel's phase, which tests every finished frame, measured 1.03-1.05x per CPU
// second without them (bench_ik, 6 pairs; the other jobs 1.00-1.01x, the same bytes). The largest
// component against the threshold: NIR folded the chain of per-DOF tests into float max, which
// lavapipe splits (ik_max; friendly-orientation 1.03x, hard 1.01x, the same bytes). Four running
// maxima, DOF k in k % 4, so that the chain of dependent selects is a quarter as long (with the
// same in ik_position_trial: friendly-orientation 1.02x, hard 1.01x, the same bytes).
bool ik_stationary_in_box(float lower[IK_MAX_DOFS], float upper[IK_MAX_DOFS], float q[IK_MAX_DOFS],
                          float gradient[IK_MAX_DOFS], float threshold) {
  vec4 maxima = vec4(0.0);
  for (uint k = 0u; k < IK_DOF_COUNT; ++k) {
    float projected = gradient[k];
    if (q[k] <= lower[k]) projected = ik_min(projected, 0.0);
    if (q[k] >= upper[k]) projected = ik_max(projected, 0.0);
    maxima[k & 3u] = ik_max(abs(projected), maxima[k & 3u]);  // a NaN component passes, as it did
  }
  return !(ik_max_of(maxima) > threshold);
}

// held_by_box: stationary, and some DOF on a bound pushed outward by more than `threshold`.
bool ik_held_by_box(float lower[IK_MAX_DOFS], float upper[IK_MAX_DOFS], float q[IK_MAX_DOFS],
                    float gradient[IK_MAX_DOFS], float threshold) {
  if (!ik_stationary_in_box(lower, upper, q, gradient, threshold)) return false;
  bool held = false;
  for (uint k = 0u; k < IK_DOF_COUNT; ++k) {
    held = held || (q[k] <= lower[k] && gradient[k] > threshold) ||
           (q[k] >= upper[k] && gradient[k] < -threshold);
  }
  return held;
}

// position_gradient: the gradient of |residual|^2 / 2, returning the stationarity threshold.
float ik_position_gradient(vec3 columns[IK_MAX_DOFS], vec3 residual,
                           out float gradient[IK_MAX_DOFS]) {
  for (uint k = 0u; k < IK_DOF_COUNT; ++k) gradient[k] = -dot(columns[k], residual);
  return IK_STATIONARITY * IK_CHAIN.reach * length(residual);
}

// Whether a DOF at value q on a bound of [lower, upper] is pushed out by a step of `step`: the
// freeze test of the descents.
bool ik_pushes_out(float q, float lower, float upper, float step) {
  return (q <= lower && step < 0.0) || (q >= upper && step > 0.0);
}

// One iteration of descend (ik_solver.hpp) up to its trial posture: the damped-least-squares
// step with damping lambda from q (columns at q, residual = aim - effector there, err its
// length), the null-space pull toward anchor (and the elbow hint's swivel), DOFs that sit on a
// bound of [lower, upper] and push out frozen, the step scaled to max_step and clamped into the
// box. The caller evaluates the trial and accepts it if its error is smaller. descending false:
// the freeze loop ends after one pass (the caller ignores trial). freeze_passes: the freeze
// loop's passes (1 to IK_DOF_COUNT + 1), for a caller that counts loop passes.
void ik_position_trial(bool descending, vec3 residual, float err, float lambda,
                       float lower[IK_MAX_DOFS], float upper[IK_MAX_DOFS],
                       float anchor[IK_MAX_DOFS], float q[IK_MAX_DOFS], vec3 columns[IK_MAX_DOFS],
                       out float trial[IK_MAX_DOFS], out uint freeze_passes) {
  uint n = IK_DOF_COUNT;
  float reach = IK_CHAIN.reach;
  float max_step = IK_CHAIN.max_step;
  float lambda_min = IK_LAMBDA_MIN * reach;
  float error_clamp = IK_ERROR_CLAMP * reach;
  float null_scale = IK_NULL_ERROR_SCALE * reach;
  bool hinted = IK_HINTED;

  float dq[IK_MAX_DOFS];
  float swivel[IK_MAX_DOFS];
  vec3 e = residual;
  if (err > error_clamp) e *= error_clamp / err;
  float damping = lambda_min / lambda;
  float pull = IK_CHAIN.null_space_gain * ik_min(1.0, err / null_scale) * damping * damping;
  if (hinted) ik_elbow_gradient(q, swivel);

  // The pull's dq, the same in every pass of the freeze loop, computed before it: lavapipe ran it
  // in every pass, and the hard job's steps take two passes or more (bench_ik, per CPU second:
  // hard 1.04x, friendly 1.01-1.03x, 2 x 3 pairs; the same bytes). The same in ik_pose_trial
  // measured 0.94x on the orientation-aware job.
  for (uint k = 0u; k < n; ++k) {
    float free_motion = anchor[k] - q[k];
    dq[k] = pull * (hinted ? free_motion + swivel[k] : free_motion);
  }
  // Each DOF's step from the last pass, kept for the trial instead of computed again after the
  // loop (hard 1.01-1.02x per CPU second, 2 x 3 pairs; the same bytes).
  float steps[IK_MAX_DOFS];
  uint frozen = 0u;  // bit k: DOF k sits on a bound and this iteration's step pushes out
  vec3 y;
  freeze_passes = 0u;
  for (;;) {
    ++freeze_passes;
    float l2 = lambda * lambda;
    float a00 = l2, a01 = 0.0, a02 = 0.0, a11 = l2, a12 = 0.0, a22 = l2;
    vec3 rhs = e;
    for (uint k = 0u; k < n; ++k) {
      // A frozen DOF's column as zero, which adds exactly nothing, instead of a `continue`
      // (hard 1.01x per wall second, the same bytes).
      vec3 jk = ((frozen >> k) & 1u) != 0u ? vec3(0.0) : columns[k];
      a00 += jk.x * jk.x;
      a01 += jk.x * jk.y;
      a02 += jk.x * jk.z;
      a11 += jk.y * jk.y;
      a12 += jk.y * jk.z;
      a22 += jk.z * jk.z;
      rhs -= jk * dq[k];
    }
    y = ik_solve_spd3(a00, a01, a02, a11, a12, a22, rhs);
    uint newly_frozen = 0u;
    for (uint k = 0u; k < n; ++k) {
      steps[k] = dot(columns[k], y) + dq[k];
      if (((frozen >> k) & 1u) == 0u && ik_pushes_out(q[k], lower[k], upper[k], steps[k])) {
        newly_frozen |= 1u << k;
      }
    }
    if (!descending || newly_frozen == 0u) break;
    frozen |= newly_frozen;
  }

  vec4 maxima = vec4(0.0);  // as in ik_stationary_in_box
  for (uint k = 0u; k < n; ++k) {
    dq[k] = ((frozen >> k) & 1u) != 0u ? 0.0 : steps[k];
    maxima[k & 3u] = ik_max(abs(dq[k]), maxima[k & 3u]);
  }
  float largest = ik_max_of(maxima);
  float scale = largest > max_step ? max_step / largest : 1.0;
  for (uint k = 0u; k < n; ++k) trial[k] = ik_clamp(q[k] + scale * dq[k], lower[k], upper[k]);
}

// IK_LIMIT_BOUND's test at q (blocked_by_box in C++): the projected gradient of
// |aim - effector|^2 / 2 over the box is ~0 and some DOF is held on a bound by a positive
// multiplier.
bool ik_blocked_by_box(float lower[IK_MAX_DOFS], float upper[IK_MAX_DOFS], float q[IK_MAX_DOFS],
                       vec3 columns[IK_MAX_DOFS], vec3 residual) {
  float gradient[IK_MAX_DOFS];
  float threshold = ik_position_gradient(columns, residual, gradient);
  return ik_held_by_box(lower, upper, q, gradient, threshold);
}

// ---- Orientation-aware IK: the mirrors of solve_spd6, rotation_vector, pose_residual,
// descend_pose (ik_pose_descending and ik_pose_trial, below) and pose_blocked_by_box in
// ik_solver.hpp. ----

// Quaternions as vec4(x, y, z, w): the product a b, and the rotation matrix (glm's mat3_cast).
vec4 ik_quat_mul(vec4 a, vec4 b) {
  return vec4(a.w * b.xyz + b.w * a.xyz + cross(a.xyz, b.xyz), a.w * b.w - dot(a.xyz, b.xyz));
}

mat3 ik_quat_to_mat3(vec4 q) {
  float xx = q.x * q.x, yy = q.y * q.y, zz = q.z * q.z;
  float xy = q.x * q.y, xz = q.x * q.z, yz = q.y * q.z;
  float wx = q.w * q.x, wy = q.w * q.y, wz = q.w * q.z;
  return mat3(1.0 - 2.0 * (yy + zz), 2.0 * (xy + wz), 2.0 * (xz - wy),  //
              2.0 * (xy - wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz + wx),  //
              2.0 * (xz + wy), 2.0 * (yz - wx), 1.0 - 2.0 * (xx + yy));
}

// The rotation vector of m, through its quaternion by the largest component (glm's quat_cast).
vec3 ik_rotation_vector(mat3 m) {
  float four_x = m[0][0] - m[1][1] - m[2][2];
  float four_y = m[1][1] - m[0][0] - m[2][2];
  float four_z = m[2][2] - m[0][0] - m[1][1];
  float four_w = m[0][0] + m[1][1] + m[2][2];
  uint biggest = 0u;
  float largest = four_w;
  if (four_x > largest) {
    largest = four_x;
    biggest = 1u;
  }
  if (four_y > largest) {
    largest = four_y;
    biggest = 2u;
  }
  if (four_z > largest) {
    largest = four_z;
    biggest = 3u;
  }
  float value = sqrt(largest + 1.0) * 0.5;
  float mult = 0.25 / value;
  vec4 q;
  if (biggest == 0u) {
    q = vec4((m[1][2] - m[2][1]) * mult, (m[2][0] - m[0][2]) * mult, (m[0][1] - m[1][0]) * mult,
             value);
  } else if (biggest == 1u) {
    q = vec4(value, (m[0][1] + m[1][0]) * mult, (m[2][0] + m[0][2]) * mult,
             (m[1][2] - m[2][1]) * mult);
  } else if (biggest == 2u) {
    q = vec4((m[0][1] + m[1][0]) * mult, value, (m[1][2] + m[2][1]) * mult,
             (m[2][0] - m[0][2]) * mult);
  } else {
    q = vec4((m[2][0] + m[0][2]) * mult, (m[1][2] + m[2][1]) * mult, value,
             (m[0][1] - m[1][0]) * mult);
  }
  if (q.w < 0.0) q = -q;
  float s = length(q.xyz);
  if (s == 0.0) return vec3(0.0);
  return q.xyz * (2.0 * atan(s, q.w) / s);
}

// Solves A y = b for symmetric positive definite 6 x 6 A = [P Q; Q^T R] by its Schur complement
// (solve_spd6 in C++): straight-line 3 x 3 algebra, no loops (lavapipe counts every loop iteration
// of an invocation against one limit).
void ik_solve_spd6(mat3 p, mat3 q, mat3 r, vec3 bp, vec3 bo, out vec3 yp, out vec3 yo) {
  mat3 p_inv = inverse(p);
  mat3 qt = transpose(q);
  mat3 schur = r - qt * p_inv * q;
  yo = inverse(schur) * (bo - qt * (p_inv * bp));
  yp = p_inv * (bp - q * yo);
}

struct IkPoseResidual {
  vec3 position;     // aim - effector
  vec3 orientation;  // rotation vector of goal R^T
  float weighted;    // sqrt(|position|^2 + w^2 |orientation|^2)
  bool converged;
};

IkPoseResidual ik_pose_residual(vec3 aim, mat3 goal, vec3 effector, mat3 rotation) {
  IkPoseResidual r;
  r.position = aim - effector;
  r.orientation = ik_rotation_vector(goal * transpose(rotation));
  float position = length(r.position);
  float angle = length(r.orientation);
  float w = IK_CHAIN.orientation_weight;
  r.weighted = sqrt(position * position + w * w * angle * angle);
  r.converged = position <= IK_CHAIN.tolerance && angle <= IK_CHAIN.orientation_tolerance;
  return r;
}

// The position-only residual in the same form: no orientation, weighted = |aim - effector|.
IkPoseResidual ik_position_residual(vec3 aim, vec3 effector) {
  IkPoseResidual r;
  r.position = aim - effector;
  r.orientation = vec3(0.0);
  r.weighted = length(r.position);
  r.converged = r.weighted <= IK_CHAIN.tolerance;
  return r;
}

// pose_gradient: the weighted residual's gradient, -(column_k . e_p + w^2 axis_k . e_o).
float ik_pose_gradient(vec3 columns[IK_MAX_DOFS], vec3 axes[IK_MAX_DOFS], IkPoseResidual residual,
                       out float gradient[IK_MAX_DOFS]) {
  float w2 = IK_CHAIN.orientation_weight * IK_CHAIN.orientation_weight;
  for (uint k = 0u; k < IK_DOF_COUNT; ++k) {
    gradient[k] = -(dot(columns[k], residual.position) + w2 * dot(axes[k], residual.orientation));
  }
  return IK_STATIONARITY * IK_CHAIN.reach * residual.weighted;
}

// pose_blocked_by_box: the LIMIT_BOUND test on the weighted residual.
bool ik_pose_blocked_by_box(float lower[IK_MAX_DOFS], float upper[IK_MAX_DOFS],
                            float q[IK_MAX_DOFS], vec3 columns[IK_MAX_DOFS], vec3 axes[IK_MAX_DOFS],
                            IkPoseResidual residual) {
  float gradient[IK_MAX_DOFS];
  float threshold = ik_pose_gradient(columns, axes, residual, gradient);
  return ik_held_by_box(lower, upper, q, gradient, threshold);
}

// ---- A descent one iteration at a time, for a caller that steps each lane's own frame (ik.comp):
// its loop test, and descend_pose's body. ----

// Whether a start's descent takes another iteration at this residual: not converged, under the
// iteration cap, and not stalled (the damping past IK_LAMBDA_MAX x reach; position-only, also a
// stationary point of the box; either, in a restart, ik_stagnant).
bool ik_pose_descending(IkPoseResidual residual, uint step, bool stalled) {
  return !residual.converged && step < IK_CHAIN.max_iterations && !stalled;
}

// stagnant in C++: whether a restart's descent, `step` iterations in, has stopped making progress;
// `checkpoint` is its error IK_PROGRESS_WINDOW iterations back (set at step 0 and at each check).
bool ik_stagnant(uint step, float error, inout float checkpoint) {
  if (step == 0u || step % IK_PROGRESS_WINDOW != 0u) return false;
  const bool slow = error > (1.0 - IK_MIN_PROGRESS) * checkpoint;
  checkpoint = error;
  return slow;
}

// One iteration of descend_pose up to its trial posture: ik_position_trial's step with 6 rows
// (the orientation rows w axis_k against w e_o) and damping lambda from q (columns, axes and
// residual at q), the null-space pull toward anchor (and the elbow hint's swivel), DOFs
// that sit on a bound of [lower, upper] and push out frozen, the step scaled to max_step and
// clamped into the box. The caller evaluates the trial (ik_forward_pose, ik_pose_residual) and
// accepts it if its weighted residual is smaller (lambda halves, down to IK_LAMBDA_MIN x reach)
// or rejects it (lambda x IK_LAMBDA_GROW). descending false: the freeze loop ends after one pass
// (the caller ignores trial; freeze_passes as in ik_position_trial).
void ik_pose_trial(bool descending, IkPoseResidual residual, float lambda, float lower[IK_MAX_DOFS],
                   float upper[IK_MAX_DOFS], float anchor[IK_MAX_DOFS], float q[IK_MAX_DOFS],
                   vec3 columns[IK_MAX_DOFS], vec3 axes[IK_MAX_DOFS], out float trial[IK_MAX_DOFS],
                   out uint freeze_passes) {
  uint n = IK_DOF_COUNT;
  float reach = IK_CHAIN.reach;
  float max_step = IK_CHAIN.max_step;
  float lambda_min = IK_LAMBDA_MIN * reach;
  float error_clamp = IK_ERROR_CLAMP * reach;
  float null_scale = IK_NULL_ERROR_SCALE * reach;
  float w = IK_CHAIN.orientation_weight;
  bool hinted = IK_HINTED;

  float dq[IK_MAX_DOFS];
  float swivel[IK_MAX_DOFS];
  vec3 ep = residual.position;
  float position_error = length(ep);
  if (position_error > error_clamp) ep *= error_clamp / position_error;
  vec3 eo = residual.orientation;
  float angle = length(eo);
  if (angle > IK_ORIENTATION_CLAMP) eo *= IK_ORIENTATION_CLAMP / angle;
  eo *= w;
  float damping = lambda_min / lambda;
  float pull =
      IK_CHAIN.null_space_gain * ik_min(1.0, residual.weighted / null_scale) * damping * damping;
  if (hinted) ik_elbow_gradient(q, swivel);

  uint frozen = 0u;  // bit k: DOF k sits on a bound and this iteration's step pushes out
  vec3 yp;
  vec3 yo;
  freeze_passes = 0u;
  for (;;) {
    ++freeze_passes;
    // J J^T + lambda^2 I by blocks: position rows P, their cross terms Q, orientation rows R.
    mat3 p_block = mat3(lambda * lambda);
    mat3 q_block = mat3(0.0);
    mat3 r_block = mat3(lambda * lambda);
    vec3 bp = ep;
    vec3 bo = eo;
    for (uint k = 0u; k < n; ++k) {
      // A frozen DOF's rows as zero, which add exactly nothing, instead of a `continue`
      // (friendly-orientation 1.12x per CPU second, the same bytes).
      bool free_dof = ((frozen >> k) & 1u) == 0u;
      vec3 jk = free_dof ? columns[k] : vec3(0.0);
      vec3 wa = free_dof ? w * axes[k] : vec3(0.0);
      p_block += outerProduct(jk, jk);
      q_block += outerProduct(jk, wa);
      r_block += outerProduct(wa, wa);
      float free_motion = anchor[k] - q[k];
      dq[k] = pull * (hinted ? free_motion + swivel[k] : free_motion);
      bp -= jk * dq[k];
      bo -= wa * dq[k];
    }
    ik_solve_spd6(p_block, q_block, r_block, bp, bo, yp, yo);
    uint newly_frozen = 0u;
    for (uint k = 0u; k < n; ++k) {
      if (((frozen >> k) & 1u) != 0u) continue;
      if (ik_pushes_out(q[k], lower[k], upper[k],
                        dot(columns[k], yp) + w * dot(axes[k], yo) + dq[k])) {
        newly_frozen |= 1u << k;
      }
    }
    if (!descending || newly_frozen == 0u) break;
    frozen |= newly_frozen;
  }

  float largest = 0.0;
  for (uint k = 0u; k < n; ++k) {
    dq[k] = ((frozen >> k) & 1u) != 0u ? 0.0 : dot(columns[k], yp) + w * dot(axes[k], yo) + dq[k];
    largest = ik_max(abs(dq[k]), largest);
  }
  float scale = largest > max_step ? max_step / largest : 1.0;
  for (uint k = 0u; k < n; ++k) trial[k] = ik_clamp(q[k] + scale * dq[k], lower[k], upper[k]);
}

#endif
