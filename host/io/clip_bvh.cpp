#include "io/clip_bvh.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <vector>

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

}  // namespace

void write_clip_bvh(const std::filesystem::path& path, const Skeleton& skeleton,
                    const ChainModel& chain, const Actor& actor, std::span<const float> joints,
                    double frame_time) {
  const std::size_t dofs = chain.dofs.size();
  const std::size_t frames = dofs == 0 ? 0 : joints.size() / dofs;
  std::vector<double> pose(skeleton.channel_count, 0.0);

  // The root joint's world transform is T(actor) R(actor) T(offset) with its channels at zero;
  // in BVH terms that is position channels R(actor) offset + actor - offset, rotation R(actor).
  const Joint& root = skeleton.joints.front();
  const glm::dmat3 rotation = glm::mat3_cast(actor.root_orientation);
  const glm::dvec3 position = actor.root_position + rotation * root.offset - root.offset;
  std::vector<int> rotation_channels;
  for (std::size_t c = 0; c < root.channels.size(); ++c) {
    const Channel ch = root.channels[c];
    const std::uint32_t at = root.first_channel + static_cast<std::uint32_t>(c);
    if (ch == Channel::Xposition) pose[at] = position.x;
    if (ch == Channel::Yposition) pose[at] = position.y;
    if (ch == Channel::Zposition) pose[at] = position.z;
    if (rotation_axis(ch) >= 0) rotation_channels.push_back(static_cast<int>(c));
  }
  if (rotation_channels.size() == 3) {
    const auto angles = euler_angles(rotation, rotation_axis(root.channels[rotation_channels[0]]),
                                     rotation_axis(root.channels[rotation_channels[1]]),
                                     rotation_axis(root.channels[rotation_channels[2]]));
    for (int n = 0; n < 3; ++n)
      pose[root.first_channel + rotation_channels[n]] = angles[n] * kDegrees;
  } else if (std::abs(std::abs(actor.root_orientation.w) - 1.0) > 1e-12) {
    throw Error(path.string() +
                ": the skeleton's root has no three rotation channels to turn it "
                "to the actor's orientation");
  }

  Motion motion;
  motion.frame_time = frame_time > 0.0 ? frame_time : 1.0 / 120.0;
  motion.frame_count = frames;
  motion.values.reserve(frames * pose.size());
  for (std::size_t f = 0; f < frames; ++f) {
    for (std::size_t k = 0; k < dofs; ++k) {
      pose[chain.dofs[k].channel] = static_cast<double>(joints[f * dofs + k]) * kDegrees;
    }
    motion.values.insert(motion.values.end(), pose.begin(), pose.end());
  }
  write_bvh(path, skeleton, motion);
}

}  // namespace massreach
