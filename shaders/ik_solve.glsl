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
//   DOF from bit 0, in place of the ones in IK_CHAIN.dofs[k].offset_axis.w.
//
//   Optionally #define IK_HINTED to a constant or specialization constant bool, whether the chain
//   has an elbow hint (IK_CHAIN.elbow_kind != 0, read per iteration without it): false compiles
//   the solve without the hint's code, which lavapipe would otherwise run under an empty mask.
//
//   Optionally #define IK_ORIENTED to a constant or specialization constant bool: true solves the
//   effector's orientation too (IK_CHAIN.orientation_weight > 0; the mirror of the orientation
//   branch of massreach::detail::solve), false (the default) compiles the position-only solve.
//
//   The file gives the pieces of one frame's solve, not its loops: the caller runs them, so that
//   it can step each lane's own frame (ik.comp). Per iteration of a start's descent:
//   ik_descending (whether to take another), ik_trial (the step to a trial posture),
//   ik_forward_pose and ik_residual at the trial, and the caller's acceptance (the trial's
//   weighted residual below the current one: take it and halve lambda down to IK_LAMBDA_MIN x
//   reach; otherwise quadruple lambda, and the descent stalls past IK_LAMBDA_MAX x reach). Starts
//   in order: the warm start, then ik_start_value's (the rest posture, the seeds), each counted
//   against the clip's IK_RESTART_BUDGET; at the end, the best start's posture, and the statuses
//   IK_CONVERGED .. IK_LIMIT_BOUND (the values of massreach::IkStatus) by ik_blocked_by_box or
//   ik_pose_blocked_by_box. massreach::detail::solve in ik_solver.hpp is the same algorithm in
//   one function.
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
#ifndef IK_ORIENTED
#define IK_ORIENTED false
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
// As in massreach/ik.hpp.
const float IK_STATIONARITY = 1e-3;
const uint IK_SEED_STARTS = 4u;
const uint IK_RESTART_BUDGET = 2048u;
const float IK_TIE_RELATIVE = 1e-3;
const float IK_RETRY_TRAVEL = 0.05;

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
    vec4 offset_axis = IK_CHAIN.dofs[k].offset_axis;
    t += r * offset_axis.xyz;
    float c = cos(q[k]);
    float s = sin(q[k]);
    // Right-handed rotation about local axis a: only the other two columns change. Branches on the
    // axis are uniform (one chain per dispatch) and keep the column indices constant.
#ifdef IK_AXES
    uint axis = (IK_AXES >> (2u * k)) & 3u;
#else
    uint axis = uint(offset_axis.w);
#endif
    if (axis == 0u) {
      vec3 ri = r[1];
      r[1] = c * ri + s * r[2];
      r[2] = c * r[2] - s * ri;
      columns[k] = r[0];
    } else if (axis == 1u) {
      vec3 ri = r[2];
      r[2] = c * ri + s * r[0];
      r[0] = c * r[0] - s * ri;
      columns[k] = r[1];
    } else {
      vec3 ri = r[0];
      r[0] = c * ri + s * r[1];
      r[1] = c * r[1] - s * ri;
      columns[k] = r[2];
    }
    joints[k] = t;
    axes[k] = columns[k];
  }
  rotation = r;
  vec3 effector = t + r * IK_CHAIN.effector_offset.xyz;
  for (uint k = 0u; k < n; ++k) columns[k] = cross(columns[k], effector - joints[k]);
  return effector;
}

// The same without the axes and the rotation (position-only: the compiler drops them).
vec3 ik_forward(float q[IK_MAX_DOFS], out vec3 columns[IK_MAX_DOFS]) {
  vec3 axes[IK_MAX_DOFS];
  mat3 rotation;
  return ik_forward_pose(q, columns, axes, rotation);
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

// The elbow hint's term at q (elbow_gradient in C++): swivel[k] = weight d . (axis_k x
// (elbow - joint_k)) / reach before the elbow DOF, 0 from it on; d the hint's direction, or the
// unit vector from the elbow toward its point. FK up to the elbow, as in ik_forward.
void ik_elbow_gradient(float q[IK_MAX_DOFS], out float swivel[IK_MAX_DOFS]) {
  uint n = IK_DOF_COUNT;
  uint elbow = IK_CHAIN.elbow_dof;
  float weight = IK_CHAIN.elbow_hint.w;
  vec3 axes[IK_MAX_DOFS];
  vec3 joints[IK_MAX_DOFS];
  mat3 r = mat3(1.0);
  vec3 t = vec3(0.0);
  for (uint k = 0u; k < n; ++k) {
    vec4 offset_axis = IK_CHAIN.dofs[k].offset_axis;
    t += r * offset_axis.xyz;
    if (k == elbow) break;
    float c = cos(q[k]);
    float s = sin(q[k]);
#ifdef IK_AXES
    uint axis = (IK_AXES >> (2u * k)) & 3u;
#else
    uint axis = uint(offset_axis.w);
#endif
    if (axis == 0u) {
      vec3 ri = r[1];
      r[1] = c * ri + s * r[2];
      r[2] = c * r[2] - s * ri;
      axes[k] = r[0];
    } else if (axis == 1u) {
      vec3 ri = r[2];
      r[2] = c * ri + s * r[0];
      r[0] = c * r[0] - s * ri;
      axes[k] = r[1];
    } else {
      vec3 ri = r[0];
      r[0] = c * ri + s * r[1];
      r[1] = c * r[1] - s * ri;
      axes[k] = r[2];
    }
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

// IK_LIMIT_BOUND's test at q (blocked_by_box in C++): the projected gradient of
// |aim - effector|^2 / 2 over the box is ~0 and some DOF is held on a bound by a positive
// multiplier.
bool ik_blocked_by_box(float lower[IK_MAX_DOFS], float upper[IK_MAX_DOFS], float q[IK_MAX_DOFS],
                       vec3 columns[IK_MAX_DOFS], vec3 residual) {
  float threshold = IK_STATIONARITY * IK_CHAIN.reach * length(residual);
  bool held = false;
  for (uint k = 0u; k < IK_DOF_COUNT; ++k) {
    float gradient = -dot(columns[k], residual);
    bool at_lower = q[k] <= lower[k];
    bool at_upper = q[k] >= upper[k];
    float projected = gradient;
    if (at_lower) projected = min(projected, 0.0);
    if (at_upper) projected = max(projected, 0.0);
    if (abs(projected) > threshold) return false;
    held = held || (at_lower && gradient > threshold) || (at_upper && gradient < -threshold);
  }
  return held;
}

// ---- Orientation-aware IK: the mirrors of solve_spd6, rotation_vector, pose_residual and
// pose_blocked_by_box in ik_solver.hpp. ----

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

// pose_blocked_by_box: the LIMIT_BOUND test on the weighted residual.
bool ik_pose_blocked_by_box(float lower[IK_MAX_DOFS], float upper[IK_MAX_DOFS],
                            float q[IK_MAX_DOFS], vec3 columns[IK_MAX_DOFS], vec3 axes[IK_MAX_DOFS],
                            IkPoseResidual residual) {
  float threshold = IK_STATIONARITY * IK_CHAIN.reach * residual.weighted;
  float w2 = IK_CHAIN.orientation_weight * IK_CHAIN.orientation_weight;
  bool held = false;
  for (uint k = 0u; k < IK_DOF_COUNT; ++k) {
    float gradient =
        -(dot(columns[k], residual.position) + w2 * dot(axes[k], residual.orientation));
    bool at_lower = q[k] <= lower[k];
    bool at_upper = q[k] >= upper[k];
    float projected = gradient;
    if (at_lower) projected = min(projected, 0.0);
    if (at_upper) projected = max(projected, 0.0);
    if (abs(projected) > threshold) return false;
    held = held || (at_lower && gradient > threshold) || (at_upper && gradient < -threshold);
  }
  return held;
}

// ---- One step of the descent, for a caller that steps each lane's own state (ik.comp). ----

// The residual at a posture with this effector and last frame's rotation: orientation-aware,
// ik_pose_residual; position-only, position = aim - effector, weighted = |position| (the
// descent's error) and converged = weighted <= tolerance.
IkPoseResidual ik_residual(vec3 aim, mat3 goal, vec3 effector, mat3 rotation) {
  if (IK_ORIENTED) return ik_pose_residual(aim, goal, effector, rotation);
  IkPoseResidual r;
  r.position = aim - effector;
  r.orientation = vec3(0.0);
  r.weighted = length(r.position);
  r.converged = r.weighted <= IK_CHAIN.tolerance;
  return r;
}

// Whether the descent (descend / descend_pose in C++) takes another iteration at this residual:
// not converged, under the iteration cap, and the damping not yet past IK_LAMBDA_MAX (stalled).
bool ik_descending(IkPoseResidual residual, uint step, bool stalled) {
  bool open = IK_ORIENTED ? !residual.converged : residual.weighted > IK_CHAIN.tolerance;
  return open && step < IK_CHAIN.max_iterations && !stalled;
}

// One descent iteration up to its trial posture (the body of descend / descend_pose in C++): the
// damped least-squares step with damping lambda from q (columns, axes, residual at q), with the
// null-space pull toward anchor (and the elbow hint's swivel), DOFs that sit on a bound of
// [lower, upper] and push out frozen, the step scaled to max_step and clamped into the box.
// Orientation-aware, 6 rows: the orientation rows w axis_k against w e_o. descending false: the
// freeze loop ends after one pass (the caller ignores trial).
void ik_trial(bool descending, IkPoseResidual residual, float lambda, float lower[IK_MAX_DOFS],
              float upper[IK_MAX_DOFS], float anchor[IK_MAX_DOFS], float q[IK_MAX_DOFS],
              vec3 columns[IK_MAX_DOFS], vec3 axes[IK_MAX_DOFS], out float trial[IK_MAX_DOFS]) {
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
  vec3 e = residual.position;
  float position_error = IK_ORIENTED ? length(e) : residual.weighted;
  if (position_error > error_clamp) e *= error_clamp / position_error;
  vec3 eo = vec3(0.0);
  if (IK_ORIENTED) {
    eo = residual.orientation;
    float angle = length(eo);
    if (angle > IK_ORIENTATION_CLAMP) eo *= IK_ORIENTATION_CLAMP / angle;
    eo *= w;
  }
  float damping = lambda_min / lambda;
  float pull =
      IK_CHAIN.null_space_gain * min(1.0, residual.weighted / null_scale) * damping * damping;
  if (hinted) ik_elbow_gradient(q, swivel);

  uint frozen = 0u;  // bit k: DOF k sits on a bound and this iteration's step pushes out
  vec3 y;
  vec3 yo = vec3(0.0);
  for (;;) {
    if (IK_ORIENTED) {
      // J J^T + lambda^2 I by blocks: position rows P, their cross terms Q, orientation rows R.
      mat3 p_block = mat3(lambda * lambda);
      mat3 q_block = mat3(0.0);
      mat3 r_block = mat3(lambda * lambda);
      vec3 bp = e;
      vec3 bo = eo;
      for (uint k = 0u; k < n; ++k) {
        if (((frozen >> k) & 1u) != 0u) continue;
        vec3 wa = w * axes[k];
        p_block += outerProduct(columns[k], columns[k]);
        q_block += outerProduct(columns[k], wa);
        r_block += outerProduct(wa, wa);
        float free_motion = anchor[k] - q[k];
        dq[k] = pull * (hinted ? free_motion + swivel[k] : free_motion);
        bp -= columns[k] * dq[k];
        bo -= wa * dq[k];
      }
      ik_solve_spd6(p_block, q_block, r_block, bp, bo, y, yo);
    } else {
      float l2 = lambda * lambda;
      float a00 = l2, a01 = 0.0, a02 = 0.0, a11 = l2, a12 = 0.0, a22 = l2;
      vec3 rhs = e;
      for (uint k = 0u; k < n; ++k) {
        if (((frozen >> k) & 1u) != 0u) continue;
        vec3 jk = columns[k];
        a00 += jk.x * jk.x;
        a01 += jk.x * jk.y;
        a02 += jk.x * jk.z;
        a11 += jk.y * jk.y;
        a12 += jk.y * jk.z;
        a22 += jk.z * jk.z;
        float free_motion = anchor[k] - q[k];
        dq[k] = pull * (hinted ? free_motion + swivel[k] : free_motion);
        rhs -= jk * dq[k];
      }
      y = ik_solve_spd3(a00, a01, a02, a11, a12, a22, rhs);
    }
    uint newly_frozen = 0u;
    for (uint k = 0u; k < n; ++k) {
      if (((frozen >> k) & 1u) != 0u) continue;
      float step_k = IK_ORIENTED ? dot(columns[k], y) + w * dot(axes[k], yo) + dq[k]
                                 : dot(columns[k], y) + dq[k];
      if ((q[k] <= lower[k] && step_k < 0.0) || (q[k] >= upper[k] && step_k > 0.0)) {
        newly_frozen |= 1u << k;
      }
    }
    if (!descending || newly_frozen == 0u) break;
    frozen |= newly_frozen;
  }

  float largest = 0.0;
  for (uint k = 0u; k < n; ++k) {
    float step_k = IK_ORIENTED ? dot(columns[k], y) + w * dot(axes[k], yo) + dq[k]
                               : dot(columns[k], y) + dq[k];
    dq[k] = ((frozen >> k) & 1u) != 0u ? 0.0 : step_k;
    largest = max(largest, abs(dq[k]));
  }
  float scale = largest > max_step ? max_step / largest : 1.0;
  for (uint k = 0u; k < n; ++k) trial[k] = clamp(q[k] + scale * dq[k], lower[k], upper[k]);
}

// DOF k of start `start` (1: the rest posture, 2..: the seeds), clamped into [lower, upper].
float ik_start_value(uint start, uint k, float lower, float upper) {
  float value =
      start == 1u ? IK_CHAIN.dofs[k].limits_rest.z : ik_seed_start(start - 2u, k, lower, upper);
  return clamp(value, lower, upper);
}
#endif
