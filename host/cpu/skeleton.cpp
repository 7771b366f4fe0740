// Skeleton queries, forward kinematics in the BVH convention, and the built-in virtual human.
#include <cmath>
#include <string>

#include <glm/gtc/matrix_transform.hpp>

#include "massreach/error.hpp"
#include "massreach/skeleton.hpp"

namespace massreach {

int Skeleton::find(std::string_view name) const {
  for (std::size_t j = 0; j < joints.size(); ++j) {
    if (joints[j].name == name) return static_cast<int>(j);
  }
  return -1;
}

std::vector<glm::dmat4> forward_kinematics(const Skeleton& skeleton,
                                           const std::vector<double>& channel_values) {
  if (channel_values.size() < skeleton.channel_count) {
    throw Error("forward_kinematics: " + std::to_string(channel_values.size()) +
                " channel values for a skeleton with " + std::to_string(skeleton.channel_count));
  }
  std::vector<glm::dmat4> world(skeleton.joints.size());
  for (std::size_t j = 0; j < skeleton.joints.size(); ++j) {
    const Joint& joint = skeleton.joints[j];
    // Position channels add to the offset whatever their place in the list; rotations follow in
    // the listed order, so the first listed is the outermost.
    glm::dvec3 translation = joint.offset;
    for (std::size_t c = 0; c < joint.channels.size(); ++c) {
      const double v = channel_values[joint.first_channel + c];
      const int k = static_cast<int>(joint.channels[c]);
      if (k < 3) translation[k] += v;
    }
    glm::dmat4 local = glm::translate(glm::dmat4(1.0), translation);
    for (std::size_t c = 0; c < joint.channels.size(); ++c) {
      const int k = static_cast<int>(joint.channels[c]);
      if (k < 3) continue;
      glm::dvec3 axis(0.0);
      axis[k - 3] = 1.0;
      local = glm::rotate(local, glm::radians(channel_values[joint.first_channel + c]), axis);
    }
    world[j] = joint.parent < 0 ? local : world[joint.parent] * local;
  }
  return world;
}

namespace {

void add(Skeleton& s, const std::string& name, const std::string& parent, glm::dvec3 offset,
         std::vector<Channel> channels) {
  Joint j;
  j.name = name;
  j.parent = parent.empty() ? -1 : s.find(parent);
  j.offset = offset;
  j.channels = std::move(channels);
  j.first_channel = s.channel_count;
  s.channel_count += static_cast<std::uint32_t>(j.channels.size());
  s.joints.push_back(std::move(j));
}

void add_end(Skeleton& s, const std::string& parent, glm::dvec3 offset) {
  add(s, parent + "_end", parent, offset, {});
  s.joints.back().end_site = true;
}

// One arm; `side` is +1 for the left (+X, the actor faces +Z) and -1 for the right.
void add_arm(Skeleton& s, const std::string& prefix, double side) {
  using C = Channel;
  // Clavicle from the sternal end to the shoulder; the shoulder sits 0.20 m beside the midline
  // (biacromial breadth ~0.40 m) at 1.41 m standing height.
  add(s, prefix + "Collar", "Chest", {side * 0.02, 0.14, 0.0}, {C::Zrotation, C::Yrotation});
  add(s, prefix + "Arm", prefix + "Collar", {side * 0.18, -0.03, 0.0},
      {C::Zrotation, C::Yrotation, C::Xrotation});
  // Elbow: flexion about the upper arm's Y (the forearm swings forward from the T-pose), then
  // twist (pronation/supination) about the forearm's own X axis.
  add(s, prefix + "ForeArm", prefix + "Arm", {side * 0.30, 0.0, 0.0}, {C::Yrotation, C::Xrotation});
  // Wrist: flexion about Z (palm down in the T-pose, so the hand flexes downward), deviation
  // about Y.
  add(s, prefix + "Hand", prefix + "ForeArm", {side * 0.26, 0.0, 0.0},
      {C::Zrotation, C::Yrotation});
  // Palm centre, about half of the 0.19 m hand length.
  add_end(s, prefix + "Hand", {side * 0.09, 0.0, 0.0});
}

void add_leg(Skeleton& s, const std::string& prefix, double side) {
  using C = Channel;
  add(s, prefix + "UpLeg", "Hips", {side * 0.09, -0.05, 0.0},
      {C::Zrotation, C::Xrotation, C::Yrotation});
  add(s, prefix + "Leg", prefix + "UpLeg", {0.0, -0.43, 0.0}, {C::Xrotation});
  add(s, prefix + "Foot", prefix + "Leg", {0.0, -0.43, 0.0}, {C::Xrotation, C::Zrotation});
  add_end(s, prefix + "Foot", {0.0, -0.07, 0.19});
}

}  // namespace

// Segment lengths after Winter's proportions for a 1.75 m adult (hip joint 0.93 m, shoulder 1.41 m,
// top of the head 1.75 m). Zero pose: T-pose, arms straight out along -X (right) and +X (left),
// palms down, like the CMU and Boxing takes. The root sits at the pelvis centre with a zero
// offset, so every BVH reader agrees on where it is; stand the actor on the floor with its root
// position kDefaultHumanPelvisHeight above it.
void scale_skeleton(Skeleton& skeleton, double metres_per_unit) {
  if (!(metres_per_unit > 0.0) || !std::isfinite(metres_per_unit)) {
    throw Error("skeleton units must be a positive number of metres, not " +
                std::to_string(metres_per_unit));
  }
  for (Joint& joint : skeleton.joints) joint.offset *= metres_per_unit;
}

Skeleton default_human() {
  using C = Channel;
  Skeleton s;
  add(s, "Hips", "", {0.0, 0.0, 0.0},
      {C::Xposition, C::Yposition, C::Zposition, C::Zrotation, C::Yrotation, C::Xrotation});
  add(s, "Spine", "Hips", {0.0, 0.10, 0.0}, {C::Zrotation, C::Xrotation, C::Yrotation});
  add(s, "Chest", "Spine", {0.0, 0.22, 0.0}, {C::Zrotation, C::Xrotation, C::Yrotation});
  add(s, "Neck", "Chest", {0.0, 0.22, 0.0}, {C::Zrotation, C::Xrotation, C::Yrotation});
  add(s, "Head", "Neck", {0.0, 0.10, 0.0}, {C::Zrotation, C::Xrotation, C::Yrotation});
  add_end(s, "Head", {0.0, 0.13, 0.0});
  add_arm(s, "Left", 1.0);
  add_arm(s, "Right", -1.0);
  add_leg(s, "Left", 1.0);
  add_leg(s, "Right", -1.0);
  return s;
}

}  // namespace massreach
