// The independent reference: eq. (1) of Ben Amor et al. written again from DESIGN.md s.1 and
// README's fallbacks, apart from build_frame()/encode()/decode() and the plan, so that the two
// implementations check each other (tests/test_verify.cpp holds them to agree).
#include "massreach/reference.hpp"

#include <cmath>
#include <vector>

#include <glm/geometric.hpp>
#include <glm/gtc/quaternion.hpp>

#include "cpu/clip_reference.hpp"

namespace massreach {

namespace {

// Below these the anchor sits on the object, and a cross product counts as undefined
// (README, "Degenerate situations").
constexpr double kOnObject = 1e-9;
constexpr double kParallel = 1e-9;

// The frame of eq. (1): its axes as rows (so R^T v is a product by rows), origin and unit length.
struct DefinitionFrame {
  glm::dvec3 origin{0.0};
  glm::dvec3 x{0.0}, y{0.0}, z{0.0};
  double unit = 1.0;
};

// The world axis least aligned with z (the lowest index on a tie): README's stand-in for `up`.
glm::dvec3 stand_in_up(const glm::dvec3& z) {
  const double ax = std::abs(z.x), ay = std::abs(z.y), az = std::abs(z.z);
  if (ax <= ay && ax <= az) return {1.0, 0.0, 0.0};
  return ay <= az ? glm::dvec3(0.0, 1.0, 0.0) : glm::dvec3(0.0, 0.0, 1.0);
}

DefinitionFrame definition_frame(const ObjectPose& object, const glm::dvec3& anchor,
                                 const glm::dvec3& up, const RetargetOptions& options) {
  DefinitionFrame f;
  f.origin = object.position;
  const glm::dvec3 s_minus_o = anchor - object.position;
  const double d = std::sqrt(glm::dot(s_minus_o, s_minus_o));
  if (d > kOnObject) {
    f.z = s_minus_o * (1.0 / d);
    f.unit = options.scale ? d : 1.0;
  } else {
    f.z = glm::normalize(glm::mat3_cast(object.orientation)[2]);
    f.unit = 1.0;
  }
  if (options.axis == AxisMode::Object) {
    // y: the object's +Y with its z component removed; x = z cross y.
    const glm::dvec3 object_y = glm::mat3_cast(object.orientation)[1];
    const glm::dvec3 y = object_y - f.z * glm::dot(f.z, object_y);
    const double norm = std::sqrt(glm::dot(y, y));
    if (norm > kParallel) {
      f.y = y * (1.0 / norm);
      f.x = glm::cross(f.z, f.y);
      return f;
    }
  }
  glm::dvec3 x = glm::cross(f.z, up);
  double norm = std::sqrt(glm::dot(x, x));
  if (!(norm > kParallel)) {
    x = glm::cross(f.z, stand_in_up(f.z));
    norm = std::sqrt(glm::dot(x, x));
  }
  f.x = x * (1.0 / norm);
  f.y = glm::cross(f.x, f.z);
  return f;
}

}  // namespace

void independent_reference_clip(const PreparedJob& job, std::uint64_t clip, IkWorkspace& ws,
                                ClipReference& out, std::span<const double> follow,
                                FollowFrom direction) {
  const std::uint64_t targets = job.situations.size();
  const Demo& demo = job.demos.demos[clip / targets];
  const Situation& target = job.situations[clip % targets];
  const RetargetOptions& options = job.spec.options;
  const bool shoulder = options.frame == FrameKind::ObjectShoulder;
  const DefinitionFrame from = definition_frame(
      demo.object, shoulder ? demo.shoulder : demo.hand.front(), job.demos.up, options);
  const DefinitionFrame to = definition_frame(
      target.object, shoulder ? target.shoulder : target.hand, job.demos.up, options);
  // p' = o' + d' R' R^T (p - o) / d: the recorded point's coordinates in the demo's frame, laid
  // out along the target's axes.
  const double scale = to.unit / from.unit;
  out.hand.resize(demo.hand.size());
  for (std::size_t f = 0; f < demo.hand.size(); ++f) {
    const glm::dvec3 v = demo.hand[f] - from.origin;
    out.hand[f] = to.origin + scale * (glm::dot(from.x, v) * to.x + glm::dot(from.y, v) * to.y +
                                       glm::dot(from.z, v) * to.z);
  }
  if (!job.plan.ik) return;

  const IkPlan& ik = *job.plan.ik;
  const std::size_t dofs = ik.chain.dofs.size();
  const std::size_t frames = out.hand.size();
  const double frame_time = demo.time.size() > 1 ? demo.time[1] - demo.time[0] : 0.0;
  out.joints.resize(frames * dofs);
  // The hand orientations through the same change of frame: R' R^T q, R' R^T = sum over the axes
  // of to.a from.a^T (a proper rotation: both bases are left-handed).
  std::vector<glm::dquat> orientations;
  if (ik.settings.orientation_weight > 0.0) {
    glm::dmat3 change(0.0);
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) {
        change[j][i] = to.x[i] * from.x[j] + to.y[i] * from.y[j] + to.z[i] * from.z[j];
      }
    }
    const glm::dquat turn = glm::quat_cast(change);
    for (const glm::dquat& q : demo.hand_orientation) {
      orientations.push_back(glm::normalize(turn * q));
    }
  }
  std::vector<FrameSolve> solves(frames);
  if (direction == FollowFrom::Previous || follow.empty()) {
    solve_clip(ik.chain, ik.settings, ik.target_base[clip % targets], out.hand, frame_time,
               rest_posture(ik.chain), out.joints, solves, ws, follow, ClipStart::Rest,
               orientations);
  } else {
    solve_clip_following_next(ik.chain, ik.settings, ik.target_base[clip % targets], out.hand,
                              frame_time, out.joints, solves, ws, follow, orientations);
  }
  store_solves(solves, out);
}

}  // namespace massreach
