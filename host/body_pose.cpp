#include "massreach/body_pose.hpp"

#include <algorithm>
#include <array>
#include <cmath>

#include <glm/gtc/matrix_transform.hpp>
#include <glm/gtc/quaternion.hpp>

#include "massreach/error.hpp"

namespace massreach {

namespace {

constexpr double kDegrees = 180.0 / 3.14159265358979323846;

int rotation_axis(Channel c) {
  return c == Channel::Xrotation   ? 0
         : c == Channel::Yrotation ? 1
         : c == Channel::Zrotation ? 2
                                   : -1;
}

// Angles (a, b, c) with R = R_i(a) R_j(b) R_k(c) for three distinct axes i, j, k (the BVH channel
// order). Even permutations of XYZ and odd ones differ only in signs.
std::array<double, 3> euler_angles(const glm::dmat3& r, int i, int j, int k) {
  const auto m = [&](int row, int col) { return r[col][row]; };
  const double sign = ((j - i + 3) % 3 == 1) ? 1.0 : -1.0;
  const double b = std::asin(std::clamp(sign * m(i, k), -1.0, 1.0));
  const double a = std::atan2(-sign * m(j, k), m(k, k));
  const double c = std::atan2(-sign * m(i, j), m(i, i));
  return {a, b, c};
}

// The joint's first child that is a joint rather than an end site, or -1.
int joint_child(const Skeleton& skeleton, int parent) {
  for (std::size_t j = 0; j < skeleton.joints.size(); ++j) {
    if (skeleton.joints[j].parent == parent && !skeleton.joints[j].end_site) {
      return static_cast<int>(j);
    }
  }
  return -1;
}

// The shortest rotation that turns direction `from` onto `to`.
glm::dmat3 rotation_between(const glm::dvec3& from, const glm::dvec3& to) {
  const glm::dvec3 a = glm::normalize(from), b = glm::normalize(to);
  const glm::dvec3 axis = glm::cross(a, b);
  const double sine = glm::length(axis);
  if (sine < 1e-12) return glm::dmat3(1.0);  // already aligned (legs never point up)
  return glm::mat3_cast(glm::angleAxis(std::atan2(sine, glm::dot(a, b)), axis / sine));
}

// Turns the hip so the leg (hip to ankle, a straight knee as in the T-pose) points down, and the
// ankle back by as much, so the foot keeps its zero-pose orientation.
void straighten_leg(const Skeleton& skeleton, const std::string& side, std::vector<double>& pose) {
  int hip = skeleton.find(side + "UpLeg");
  if (hip < 0) hip = skeleton.find(side + "Hip");
  const int knee = hip < 0 ? -1 : joint_child(skeleton, hip);
  const int ankle = knee < 0 ? -1 : joint_child(skeleton, knee);
  if (ankle < 0) return;
  const glm::dmat3 turn = rotation_between(
      skeleton.joints[knee].offset + skeleton.joints[ankle].offset, glm::dvec3(0.0, -1.0, 0.0));
  if (turn == glm::dmat3(1.0)) return;
  set_joint_rotation(skeleton.joints[hip], turn, pose);
  set_joint_rotation(skeleton.joints[ankle], glm::transpose(turn), pose);
}

}  // namespace

std::optional<std::pair<std::string, std::string>> known_arm_chain(const Skeleton& skeleton,
                                                                   bool left) {
  const std::string side = left ? "Left" : "Right";
  for (const auto& [base, effector] :
       {std::pair{"Arm", "Hand_end"}, std::pair{"Arm", "Hand"}, std::pair{"Shoulder", "Wrist"}}) {
    if (skeleton.find(side + base) >= 0 && skeleton.find(side + effector) >= 0) {
      return std::pair{side + base, side + effector};
    }
  }
  return std::nullopt;
}

void set_joint_rotation(const Joint& joint, const glm::dmat3& rotation, std::vector<double>& pose) {
  // The joint's rotation axes in its order, then the ones it lacks: zero angles there leave the
  // product as the joint's own channels make it.
  std::array<int, 3> axes{};
  std::array<int, 3> channel{-1, -1, -1};
  int n = 0;
  for (std::size_t c = 0; c < joint.channels.size(); ++c) {
    const int axis = rotation_axis(joint.channels[c]);
    if (axis < 0) continue;
    channel[n] = static_cast<int>(c);
    axes[n++] = axis;
  }
  for (int axis = 0; axis < 3; ++axis) {
    if (std::find(axes.begin(), axes.begin() + n, axis) == axes.begin() + n) axes[n++] = axis;
  }
  const std::array<double, 3> angles = euler_angles(rotation, axes[0], axes[1], axes[2]);
  for (int k = 0; k < 3; ++k) {
    if (channel[k] >= 0) {
      pose[joint.first_channel + channel[k]] = angles[k] * kDegrees;
    } else if (std::abs(angles[k]) > 1e-9) {
      throw Error("joint " + joint.name + " has no three rotation channels to take this rotation");
    }
  }
}

std::vector<double> natural_body_pose(const Skeleton& skeleton) {
  std::vector<double> pose(skeleton.channel_count, 0.0);
  for (const bool left : {false, true}) {
    const auto arm = known_arm_chain(skeleton, left);
    if (!arm) continue;
    ChainModel chain = make_chain(skeleton, "(natural pose)", arm->first, arm->second);
    apply_default_limits(chain, skeleton);
    for (const ChainDof& dof : chain.dofs) pose[dof.channel] = dof.rest * kDegrees;
    straighten_leg(skeleton, left ? "Left" : "Right", pose);
  }
  return pose;
}

std::vector<double> motion_frame(const Skeleton& skeleton, const Motion& motion,
                                 const std::string& file, std::uint64_t frame) {
  if (frame >= motion.frame_count) {
    throw InputError(file, "MOTION",
                     "no frame " + std::to_string(frame) + ": the file holds " +
                         std::to_string(motion.frame_count) + " frames (counted from 0)");
  }
  const auto first =
      motion.values.begin() + static_cast<std::ptrdiff_t>(frame * skeleton.channel_count);
  return {first, first + skeleton.channel_count};
}

void follow_body_pose(ChainModel& chain, const Skeleton& skeleton,
                      std::span<const double> body_pose) {
  const int parent = skeleton.joints[chain.base_joint].parent;
  if (parent < 0) return;
  std::vector<double> pose(body_pose.begin(), body_pose.end());
  const Joint& root = skeleton.joints.front();
  std::fill_n(pose.begin() + root.first_channel, root.channels.size(), 0.0);
  // With the root's channels at zero its world frame is T(root offset), as make_chain takes it.
  chain.base_in_root = forward_kinematics(skeleton, pose)[parent];
}

}  // namespace massreach
