#include "massreach/frames.hpp"

#include <cmath>

#include <glm/geometric.hpp>
#include <glm/gtc/quaternion.hpp>

namespace massreach {

namespace {

// The world axis least aligned with `z`: the fallback reference when eq. (1)'s cross product
// vanishes. Ties go to the lower axis index, so the choice is deterministic.
glm::dvec3 least_aligned_axis(const glm::dvec3& z) {
  const glm::dvec3 a = glm::abs(z);
  if (a.x <= a.y && a.x <= a.z) return {1.0, 0.0, 0.0};
  if (a.y <= a.z) return {0.0, 1.0, 0.0};
  return {0.0, 0.0, 1.0};
}

// x = z cross ref (normalised), y = x cross z, as in eq. (1). Returns false when ref is parallel
// to z and the basis is undefined.
bool basis_from_reference(const glm::dvec3& z, const glm::dvec3& ref, glm::dmat3& basis) {
  const glm::dvec3 x = glm::cross(z, ref);
  const double norm = glm::length(x);
  if (!(norm > kMinCrossNorm)) return false;
  const glm::dvec3 xn = x / norm;
  basis = glm::dmat3(xn, glm::cross(xn, z), z);
  return true;
}

}  // namespace

const char* to_string(FrameKind kind) {
  return kind == FrameKind::ObjectShoulder ? "object-shoulder" : "object-hand";
}

const char* to_string(AxisMode axis) {
  return axis == AxisMode::Up ? "up" : "object";
}

std::vector<std::string> frame_flag_names(std::uint32_t flags) {
  std::vector<std::string> names;
  if (flags & kDegenerateDistance) names.emplace_back("degenerate-distance");
  if (flags & kDegenerateUp) names.emplace_back("degenerate-up");
  if (flags & kDegenerateObjectAxis) names.emplace_back("degenerate-object-axis");
  return names;
}

glm::dquat frame_rotation(const Frame& f) {
  glm::dmat3 proper = f.basis;
  proper[2] = -proper[2];
  return glm::normalize(glm::quat_cast(proper));
}

Frame build_frame(const ObjectPose& object, const glm::dvec3& anchor, const glm::dvec3& up,
                  AxisMode axis, bool scale) {
  Frame frame;
  frame.origin = object.position;
  const glm::dvec3 offset = anchor - object.position;
  const double distance = glm::length(offset);
  glm::dvec3 z;
  if (distance > kMinFrameDistance) {
    z = offset / distance;
    frame.scale = scale ? distance : 1.0;
  } else {
    z = glm::normalize(object.orientation * glm::dvec3(0.0, 0.0, 1.0));
    frame.scale = 1.0;
    frame.flags |= kDegenerateDistance;
  }

  if (axis == AxisMode::Object) {
    // y follows the object's local +Y made orthogonal to z; x completes the basis (x = z cross y,
    // the same handedness as eq. (1)).
    const glm::dvec3 object_y = object.orientation * glm::dvec3(0.0, 1.0, 0.0);
    const glm::dvec3 y = object_y - glm::dot(object_y, z) * z;
    const double norm = glm::length(y);
    if (norm > kMinCrossNorm) {
      const glm::dvec3 yn = y / norm;
      frame.basis = glm::dmat3(glm::cross(z, yn), yn, z);
      return frame;
    }
    frame.flags |= kDegenerateObjectAxis;
  }
  if (!basis_from_reference(z, up, frame.basis)) {
    frame.flags |= kDegenerateUp;
    basis_from_reference(z, least_aligned_axis(z), frame.basis);
  }
  return frame;
}

}  // namespace massreach
