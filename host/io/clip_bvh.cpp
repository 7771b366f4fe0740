#include "io/clip_bvh.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include <glm/gtc/quaternion.hpp>

#include "massreach/body_pose.hpp"
#include "massreach/error.hpp"

namespace massreach {

namespace {

constexpr double kDegrees = 180.0 / 3.14159265358979323846;

bool is_rotation(Channel c) {
  return c == Channel::Xrotation || c == Channel::Yrotation || c == Channel::Zrotation;
}

// `skeleton` with three rotation channels on every joint that has any: its own in its order, then
// the axes it lacks. `moved[c]` is where channel c of `skeleton` lands in a frame of the result.
Skeleton with_three_rotations(const Skeleton& skeleton, std::vector<std::uint32_t>& moved) {
  Skeleton out = skeleton;
  out.channel_count = 0;
  moved.assign(skeleton.channel_count, 0);
  for (Joint& joint : out.joints) {
    for (std::size_t c = 0; c < joint.channels.size(); ++c) {
      moved[joint.first_channel + c] = out.channel_count + static_cast<std::uint32_t>(c);
    }
    if (std::any_of(joint.channels.begin(), joint.channels.end(), is_rotation)) {
      for (const Channel axis : {Channel::Xrotation, Channel::Yrotation, Channel::Zrotation}) {
        if (std::find(joint.channels.begin(), joint.channels.end(), axis) == joint.channels.end()) {
          joint.channels.push_back(axis);
        }
      }
    }
    joint.first_channel = out.channel_count;
    out.channel_count += static_cast<std::uint32_t>(joint.channels.size());
  }
  return out;
}

}  // namespace

void write_clip_bvh(const std::filesystem::path& path, const Skeleton& skeleton,
                    const ChainModel& chain, const Actor& actor, std::span<const float> joints,
                    double frame_time, std::span<const double> body_pose) {
  if (!body_pose.empty() && body_pose.size() != skeleton.channel_count) {
    throw Error(path.string() + ": a body pose of " + std::to_string(body_pose.size()) +
                " values for a skeleton with " + std::to_string(skeleton.channel_count) +
                " channels");
  }
  const std::size_t dofs = chain.dofs.size();
  const std::size_t frames = dofs == 0 ? 0 : joints.size() / dofs;
  std::vector<std::uint32_t> moved;
  const Skeleton written = with_three_rotations(skeleton, moved);
  std::vector<double> pose(written.channel_count, 0.0);
  for (std::size_t c = 0; c < body_pose.size(); ++c) pose[moved[c]] = body_pose[c];
  // The chain's joints (base down to the effector's parent) move only by their DOFs.
  for (int j = skeleton.joints[chain.effector_joint].parent; j >= 0;
       j = skeleton.joints[j].parent) {
    const Joint& joint = written.joints[j];
    std::fill_n(pose.begin() + joint.first_channel, joint.channels.size(), 0.0);
    if (j == chain.base_joint) break;
  }

  // The root joint's world transform is T(actor) R(actor) T(offset) with its channels at zero;
  // in BVH terms that is position channels R(actor) offset + actor - offset, rotation R(actor).
  const Joint& root = written.joints.front();
  const glm::dmat3 rotation = glm::mat3_cast(actor.root_orientation);
  const glm::dvec3 position = actor.root_position + rotation * root.offset - root.offset;
  std::fill_n(pose.begin() + root.first_channel, root.channels.size(), 0.0);
  for (std::size_t c = 0; c < root.channels.size(); ++c) {
    const int axis = static_cast<int>(root.channels[c]);
    if (axis < 3) pose[root.first_channel + c] = position[axis];
  }
  if (std::any_of(root.channels.begin(), root.channels.end(), is_rotation)) {
    set_joint_rotation(root, rotation, pose);
  } else if (std::abs(std::abs(actor.root_orientation.w) - 1.0) > 1e-12) {
    throw Error(path.string() +
                ": the skeleton's root has no rotation channels to turn it to the actor's "
                "orientation");
  }

  Motion motion;
  motion.frame_time = frame_time > 0.0 ? frame_time : 1.0 / 120.0;
  motion.frame_count = frames;
  motion.values.reserve(frames * pose.size());
  for (std::size_t f = 0; f < frames; ++f) {
    for (std::size_t k = 0; k < dofs; ++k) {
      pose[moved[chain.dofs[k].channel]] = static_cast<double>(joints[f * dofs + k]) * kDegrees;
    }
    motion.values.insert(motion.values.end(), pose.begin(), pose.end());
  }
  write_bvh(path, written, motion);
}

}  // namespace massreach
