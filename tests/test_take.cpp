// Motion-capture takes: forward kinematics of the installed takes against the assimp library,
// hand_orientation against assimp's world rotations, and the take options.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include <assimp/scene.h>
#include <assimp/Importer.hpp>
#include <catch2/catch.hpp>
#include <glm/gtc/matrix_transform.hpp>
#include <glm/gtc/quaternion.hpp>
#include <nlohmann/json.hpp>

#include "massreach/body_pose.hpp"
#include "massreach/error.hpp"
#include "massreach/io.hpp"
#include "massreach/skeleton.hpp"
#include "massreach/take.hpp"
#include "support.hpp"

using namespace massreach;
using namespace massreach::test;
using Catch::Matchers::Contains;
namespace fs = std::filesystem;

namespace {

const fs::path kBoxing = kBvhDir / "Boxing_Toes.bvh";

// A take as the assimp library reads it: per frame, the world transform of every node, composed
// here in double from assimp's own per-key local transforms (its keys are single precision).
class AssimpTake {
 public:
  explicit AssimpTake(const fs::path& file) {
    scene_ = importer_.ReadFile(file.string(), 0);
    if (scene_ == nullptr || scene_->mNumAnimations != 1) {
      throw std::runtime_error(file.string() + ": assimp: " + importer_.GetErrorString());
    }
    const aiAnimation& animation = *scene_->mAnimations[0];
    for (unsigned c = 0; c < animation.mNumChannels; ++c) {
      channels_[animation.mChannels[c]->mNodeName.C_Str()] = animation.mChannels[c];
    }
  }

  // World transforms of frame f by node name.
  std::map<std::string, glm::dmat4> world(unsigned frame) const {
    std::map<std::string, glm::dmat4> out;
    add(*scene_->mRootNode, glm::dmat4(1.0), frame, out);
    return out;
  }

  unsigned frames() const { return scene_->mAnimations[0]->mChannels[0]->mNumRotationKeys; }

  // The node assimp makes of a massreach joint: end sites are "EndSite_<parent>".
  static std::string node_name(const Joint& joint, const Skeleton& skeleton) {
    return joint.end_site ? "EndSite_" + skeleton.joints[joint.parent].name : joint.name;
  }

 private:
  void add(const aiNode& node, const glm::dmat4& parent, unsigned frame,
           std::map<std::string, glm::dmat4>& out) const {
    const glm::dmat4 world = parent * local(node, frame);
    out[node.mName.C_Str()] = world;
    for (unsigned c = 0; c < node.mNumChildren; ++c) add(*node.mChildren[c], world, frame, out);
  }

  glm::dmat4 local(const aiNode& node, unsigned frame) const {
    const auto it = channels_.find(node.mName.C_Str());
    if (it == channels_.end()) {
      const aiMatrix4x4& m = node.mTransformation;  // row-major
      glm::dmat4 g(1.0);
      for (int r = 0; r < 4; ++r) {
        for (int c = 0; c < 4; ++c) g[c][r] = m[static_cast<unsigned>(r)][static_cast<unsigned>(c)];
      }
      return g;
    }
    const aiNodeAnim& ch = *it->second;
    const aiVector3D& p = ch.mPositionKeys[std::min(frame, ch.mNumPositionKeys - 1)].mValue;
    const aiQuaternion& q = ch.mRotationKeys[std::min(frame, ch.mNumRotationKeys - 1)].mValue;
    const aiVector3D& s = ch.mScalingKeys[std::min(frame, ch.mNumScalingKeys - 1)].mValue;
    return glm::translate(glm::dmat4(1.0), glm::dvec3(p.x, p.y, p.z)) *
           glm::mat4_cast(glm::dquat(q.w, q.x, q.y, q.z)) *
           glm::scale(glm::dmat4(1.0), glm::dvec3(s.x, s.y, s.z));
  }

  Assimp::Importer importer_;
  const aiScene* scene_ = nullptr;
  std::map<std::string, const aiNodeAnim*> channels_;
};

// Sign-blind distance between unit quaternions: q and -q are one rotation.
double quaternion_distance(const glm::dquat& a, const glm::dquat& b) {
  const glm::dvec4 x(a.w, a.x, a.y, a.z);
  const glm::dvec4 y(b.w, b.x, b.y, b.z);
  return std::min(glm::length(x - y), glm::length(x + y));
}

glm::dquat rotation_of(const glm::dmat4& m) {
  return glm::normalize(glm::quat_cast(glm::dmat3(m)));
}

// Frames 0, 1, the last, and `count` more spread evenly.
std::vector<unsigned> sample_frames(unsigned frames, unsigned count) {
  std::vector<unsigned> out{0, 1, frames - 1};
  for (unsigned i = 1; i <= count; ++i) out.push_back(i * (frames - 1) / (count + 1));
  return out;
}

}  // namespace

TEST_CASE("FK of the installed takes agrees with the assimp library", "[cpu][take]") {
  for (const char* name : {"01_01.bvh", "01_03.bvh", "Boxing_Toes.bvh"}) {
    INFO(name);
    const BvhFile take = read_bvh(kBvhDir / name);
    const AssimpTake assimp(kBvhDir / name);
    REQUIRE(assimp.frames() == take.motion.frame_count);
    double worst = 0.0;   // take units
    double extent = 0.0;  // the farthest joint from the origin, take units
    for (const unsigned f : sample_frames(assimp.frames(), 20)) {
      const std::vector<glm::dmat4> ours =
          forward_kinematics(take.skeleton, motion_frame(take.skeleton, take.motion, name, f));
      const std::map<std::string, glm::dmat4> theirs = assimp.world(f);
      for (std::size_t j = 0; j < take.skeleton.joints.size(); ++j) {
        const Joint& joint = take.skeleton.joints[j];
        const auto it = theirs.find(AssimpTake::node_name(joint, take.skeleton));
        REQUIRE(it != theirs.end());
        worst = std::max(worst, glm::distance(glm::dvec3(ours[j][3]), glm::dvec3(it->second[3])));
        extent = std::max(extent, glm::length(glm::dvec3(it->second[3])));
      }
    }
    // Debian's assimp is built in single precision (ASSIMP_DOUBLE_PRECISION off): its position
    // and rotation keys are floats, whose rounding (6e-8 relative per key, composed down a chain
    // of ten) alone moves a joint 1e-5 units on takes 100 units across. So the bound is 1e-6 of
    // the take's extent; a wrong rotation order or sign would be off by whole units.
    INFO("largest difference " << worst << " units, extent " << extent << " units");
    CHECK(worst < 1e-6 * extent);
  }
}

TEST_CASE("hand_orientation of a segment is the effector's world rotation that assimp gives",
          "[cpu][take]") {
  const TempDir dir;
  const CliRun run = run_cli(
      {"segment", kBoxing.string(), "--units", "cm", "--out", (dir / "demos.json").string()});
  REQUIRE(run.exit_code == 0);
  const DemoSet set = read_demos(dir / "demos.json");
  REQUIRE(set.demos.size() >= 2);
  const AssimpTake assimp(kBoxing);
  for (std::size_t d = 0; d < 2; ++d) {
    const Demo& demo = set.demos[d];
    INFO(demo.name);
    REQUIRE(demo.source);
    CHECK(demo.source->file == kBoxing.string());
    const std::uint64_t first = demo.source->first_frame;
    std::string name = "Boxing_Toes:";
    name += std::to_string(first) + "-" + std::to_string(demo.source->last_frame);
    CHECK(demo.name == name);
    REQUIRE(demo.hand.size() == demo.source->last_frame - first + 1);
    REQUIRE(demo.hand_orientation.size() == demo.hand.size());
    double rotation = 0.0, position = 0.0;
    for (std::size_t i = 0; i < demo.hand.size(); ++i) {
      const auto world = assimp.world(static_cast<unsigned>(first + i));
      rotation = std::max(rotation, quaternion_distance(demo.hand_orientation[i],
                                                        rotation_of(world.at("RightWrist"))));
      position = std::max(
          position, glm::distance(demo.hand[i], 0.01 * glm::dvec3(world.at("RightWrist")[3])));
      CHECK(demo.time[i] == Approx(0.01 * static_cast<double>(i)).margin(1e-12));
    }
    CHECK(rotation < 1e-6);
    // Positions as in the FK test: within 1e-6 of the take's extent (180 cm), assimp's floats.
    CHECK(position < 1e-6 * 1.8);
    const glm::dvec3 shoulder(assimp.world(static_cast<unsigned>(first)).at("RightShoulder")[3]);
    CHECK(glm::distance(demo.shoulder, 0.01 * shoulder) < 1e-6 * 1.8);
    CHECK(demo.object.position == demo.hand.back());
    CHECK(demo.object.orientation == glm::dquat(1, 0, 0, 0));
  }
}

TEST_CASE("take options: units and frame ranges", "[cpu][take]") {
  CHECK(parse_units("m", "--units") == 1.0);
  CHECK(parse_units("cm", "--units") == 0.01);
  CHECK(parse_units("mm", "--units") == 0.001);
  CHECK(parse_units("inch", "--units") == 0.0254);
  CHECK(parse_units("0.056444", "--units") == 0.056444);
  for (const char* bad : {"", "feet", "-1", "0", "1e999", "2x"}) {
    INFO(bad);
    CHECK_THROWS_WITH(parse_units(bad, "--units"),
                      Contains("--units") && Contains("expected metres per unit"));
  }
  const FrameRange range = parse_frame_range("10:250", "--frames");
  CHECK(range.first == 10);
  CHECK(range.last == 250);
  CHECK_THROWS_WITH(parse_frame_range("20:10", "--frames"),
                    Contains("the last frame must come after the first"));
  for (const char* bad : {"10", "a:b", "-1:5", ":5", "1:"}) {
    INFO(bad);
    CHECK_THROWS_WITH(parse_frame_range(bad, "--frames"), Contains("expected A:B"));
  }
}

TEST_CASE("segment --frames takes one range by hand", "[cpu][take]") {
  TakeOptions options;
  options.joints.metres_per_unit = 0.056444;
  options.frames = FrameRange{100, 219};
  const DemoSet set = read_take_demos(kBvhDir / "01_01.bvh", options);
  REQUIRE(set.demos.size() == 1);
  const Demo& demo = set.demos[0];
  CHECK(demo.name == "01_01:100-219");
  REQUIRE(demo.time.size() == 120);
  CHECK(demo.time.back() == Approx(119 * 0.0083333).epsilon(1e-12));
  // The CMU naming's defaults: the shoulder joint RightArm and the effector RightHand.
  const BvhFile take = read_bvh(kBvhDir / "01_01.bvh");
  const std::vector<glm::dmat4> world =
      forward_kinematics(take.skeleton, motion_frame(take.skeleton, take.motion, "01_01", 100));
  CHECK(glm::distance(demo.shoulder,
                      0.056444 * glm::dvec3(world[take.skeleton.find("RightArm")][3])) < 1e-12);
  CHECK(glm::distance(demo.hand[0],
                      0.056444 * glm::dvec3(world[take.skeleton.find("RightHand")][3])) < 1e-12);
}

TEST_CASE("demos with hand_orientation and source round-trip; files without them stay valid",
          "[cpu][take]") {
  const TempDir dir;
  DemoSet set;
  Demo demo;
  demo.name = "take:3-5";
  demo.time = {0.0, 0.01, 0.02};
  demo.hand = {{0.1, 1.2, 0.3}, {0.11, 1.21, 0.31}, {0.125, 1.2, 0.333}};
  demo.shoulder = {-0.2, 1.4, 0.0};
  demo.object.position = {0.2, 1.0, 0.5};
  demo.hand_orientation = {glm::normalize(glm::dquat(0.9, 0.1, 0.2, 0.3)),
                           glm::normalize(glm::dquat(0.8, 0.1, 0.3, 0.3)),
                           glm::dquat(1.0, 0.0, 0.0, 0.0)};
  demo.source = DemoSource{"/data/take.bvh", 3, 5};
  set.demos.push_back(demo);
  write_demos(dir / "demos.json", set);
  CHECK_FALSE(fs::exists(dir / "demos.json.partial"));
  const DemoSet back = read_demos(dir / "demos.json");
  REQUIRE(back.demos.size() == 1);
  const Demo& d = back.demos[0];
  CHECK(d.name == demo.name);
  CHECK(d.time == demo.time);
  CHECK(d.hand == demo.hand);
  REQUIRE(d.hand_orientation.size() == 3);
  for (std::size_t i = 0; i < 3; ++i) {
    CHECK(quaternion_distance(d.hand_orientation[i], demo.hand_orientation[i]) < 1e-15);
  }
  REQUIRE(d.source);
  CHECK(d.source->file == "/data/take.bvh");
  CHECK(d.source->first_frame == 3);
  CHECK(d.source->last_frame == 5);

  // The same file without the optional fields.
  nlohmann::json doc = nlohmann::json::parse(read_text(dir / "demos.json"));
  doc["demos"][0].erase("hand_orientation");
  doc["demos"][0].erase("source");
  const DemoSet plain = read_demos(write_text(dir / "plain.json", doc.dump()));
  CHECK(plain.demos[0].hand_orientation.empty());
  CHECK_FALSE(plain.demos[0].source);

  const auto fails = [&](const std::string& pointer, const nlohmann::json& value) {
    nlohmann::json bad = nlohmann::json::parse(read_text(dir / "demos.json"));
    bad[nlohmann::json::json_pointer(pointer)] = value;
    const fs::path file = write_text(dir / "bad.json", bad.dump());
    try {
      read_demos(file);
    } catch (const InputError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  CHECK_THAT(fails("/demos/0/hand_orientation", nlohmann::json::array({{1, 0, 0, 0}})),
             Contains("demos[0].hand_orientation: expected one rotation per time sample (3), "
                      "found 1"));
  CHECK_THAT(fails("/demos/0/hand_orientation/1", {0, 0, 0, 0}),
             Contains("demos[0].hand_orientation[1]: expected a rotation quaternion"));
  CHECK_THAT(fails("/demos/0/hand_orientation/2", {1, 0, 0}),
             Contains("demos[0].hand_orientation[2]: expected an array of 4 numbers"));
  CHECK_THAT(fails("/demos/0/hand_orientation", "up"),
             Contains("demos[0].hand_orientation: expected an array, found a string"));
  CHECK_THAT(fails("/demos/0/source/frames", {5, 3}),
             Contains("demos[0].source.frames[1]: expected a last frame after the first (5)"));
  CHECK_THAT(fails("/demos/0/source/frames/0", 1.5),
             Contains("demos[0].source.frames[0]: expected a frame number"));
  CHECK_THAT(fails("/demos/0/source/file", ""),
             Contains("demos[0].source.file: expected a non-empty file name"));
  CHECK_THAT(fails("/demos/0/source/take", 1), Contains("demos[0].source.take: unknown field"));
}
