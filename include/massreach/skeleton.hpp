#pragma once
// Skeletons as BVH describes them: a joint hierarchy with offsets and channels, and motion data.
#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include <glm/mat4x4.hpp>
#include <glm/vec3.hpp>

namespace massreach {

enum class Channel : std::uint8_t {
  Xposition,
  Yposition,
  Zposition,
  Xrotation,
  Yrotation,
  Zrotation
};

const char* to_string(Channel channel);  // "Xposition" ... "Zrotation"

struct Joint {
  std::string name;  // end sites are named "<parent>_end"
  int parent = -1;   // index into Skeleton::joints; parents come before children
  glm::dvec3 offset{0.0};
  std::vector<Channel> channels;  // in the order the BVH lists them
  bool end_site = false;
  std::uint32_t first_channel = 0;  // index of channels[0] in a motion frame
};

struct Skeleton {
  std::vector<Joint> joints;
  std::uint32_t channel_count = 0;

  // Index of the joint named `name`, or -1.
  int find(std::string_view name) const;
};

struct Motion {
  double frame_time = 1.0 / 30.0;  // seconds
  std::uint64_t frame_count = 0;
  std::vector<double> values;  // frame_count x channel_count, degrees for rotations as in BVH
};

struct BvhFile {
  Skeleton skeleton;
  Motion motion;
};

// Reads a BVH file. Throws InputError naming the file and the line on any malformed input.
BvhFile read_bvh(const std::filesystem::path& path);

// Writes a BVH file that other programs (assimp, Blender) open. Rotations in degrees.
void write_bvh(const std::filesystem::path& path, const Skeleton& skeleton, const Motion& motion);

// The built-in virtual human (anthropometric segment lengths, metres, +Y up, facing +Z), with both
// arms. Its right arm chain RightArm:RightHand_end has 7 rotational DOFs. Zero pose: a T-pose,
// palms down; the root (Hips, zero offset) is the pelvis centre, kDefaultHumanPelvisHeight above
// the soles.
Skeleton default_human();
inline constexpr double kDefaultHumanPelvisHeight = 0.98;  // metres

// Converts a skeleton to metres: multiplies every offset by `metres_per_unit` (0.01 for a BVH in
// centimetres). Rotations are unchanged.
void scale_skeleton(Skeleton& skeleton, double metres_per_unit);

// World transform of every joint for one frame of channel values (rotations in degrees).
std::vector<glm::dmat4> forward_kinematics(const Skeleton& skeleton,
                                           const std::vector<double>& channel_values);

}  // namespace massreach
