#pragma once
// The coordinate systems of Ben Amor et al. 2007, eq. (1), with distance scaling (DESIGN.md s.1).
#include <cstdint>
#include <string>
#include <vector>

#include <glm/gtc/quaternion.hpp>
#include <glm/mat3x3.hpp>
#include <glm/vec3.hpp>

#include "massreach/job.hpp"

namespace massreach {

// Why a frame fell back from eq. (1). Clips inherit the flags of both frames they use.
enum FrameFlag : std::uint32_t {
  kFrameOk = 0,
  kDegenerateDistance = 1u << 0,    // shoulder (or hand) at the object: z and d are undefined
  kDegenerateUp = 1u << 1,          // z parallel to up: x = z x up is undefined
  kDegenerateObjectAxis = 1u << 2,  // axis=object and the object's +Y parallel to z
};

// Below this distance (metres) the anchor counts as sitting on the object.
inline constexpr double kMinFrameDistance = 1e-9;
// Below this |z x ref| the cross product counts as undefined.
inline constexpr double kMinCrossNorm = 1e-9;

std::vector<std::string> frame_flag_names(std::uint32_t flags);

// A right-angled frame: origin, axes as columns of `basis`, unit length `scale`.
struct Frame {
  glm::dvec3 origin{0.0};
  glm::dmat3 basis{1.0};  // columns x, y, z (left-handed as in eq. (1): y = x cross z)
  double scale = 1.0;
  std::uint32_t flags = kFrameOk;
};

// Builds the frame of eq. (1) from the object pose and the anchor (shoulder or start hand).
// Fallbacks, each flagged: anchor at the object -> z is the object's local +Z and d = 1;
// z parallel to the reference axis -> the world axis least aligned with z stands in for it;
// axis=object with the object's +Y parallel to z -> falls back to `up`.
Frame build_frame(const ObjectPose& object, const glm::dvec3& anchor, const glm::dvec3& up,
                  AxisMode axis, bool scale);

// local = R^T (p - o) / d
inline glm::dvec3 encode(const Frame& f, const glm::dvec3& p) {
  return glm::transpose(f.basis) * (p - f.origin) / f.scale;
}
// p = o + d R local
inline glm::dvec3 decode(const Frame& f, const glm::dvec3& local) {
  return f.origin + f.scale * (f.basis * local);
}

// Orientations go through eq. (1)'s rotation part, R_target R_demo^T, a proper rotation: both
// bases are left-handed (det -1), so the product has det +1. A basis with its z axis reversed is a
// proper rotation P = R diag(1, 1, -1), and P_target P_demo^T = R_target R_demo^T: an orientation
// encodes as the quaternion of P_demo^T q and decodes as P_target local, like a point.
glm::dquat frame_rotation(const Frame& f);  // the quaternion of P
inline glm::dquat encode_orientation(const Frame& f, const glm::dquat& world) {
  return glm::conjugate(frame_rotation(f)) * world;
}
inline glm::dquat decode_orientation(const Frame& f, const glm::dquat& local) {
  return frame_rotation(f) * local;
}

}  // namespace massreach
