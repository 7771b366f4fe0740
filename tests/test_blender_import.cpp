// Every kind of BVH clip massreach writes, opened by the programs animators use: Blender (its own
// BVH importer, headless) and assimp put the effector where hand.npy says, frame by frame.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include <catch2/catch.hpp>
#include <glm/gtc/matrix_transform.hpp>
#include <glm/gtc/quaternion.hpp>
#include <nlohmann/json.hpp>

#include "massreach/body_pose.hpp"
#include "massreach/defaults.hpp"
#include "massreach/ik.hpp"
#include "massreach/io.hpp"
#include "massreach/skeleton.hpp"
#include "support.hpp"

using namespace massreach;
using namespace massreach::test;
namespace fs = std::filesystem;

namespace {

// Converged frames: the importer's effector within this of hand.npy (the bound; Blender
// computes in float, assimp's dump prints six decimals).
constexpr double kImportTolerance = 1e-4;
constexpr std::uint64_t kClipsPerKind = 4;

// One kind of clip: a skeleton (empty: the built-in human), its units, and the frame of the
// skeleton's own take that poses the body (none: the natural pose).
struct ClipKind {
  std::string name;
  fs::path skeleton;
  double units = 1.0;
  std::optional<std::uint64_t> body_frame;
};

// A written clip and what massreach says about it.
struct WrittenClip {
  fs::path bvh;
  std::string effector;              // massreach joint name
  std::vector<glm::dvec3> hand;      // hand.npy rows of the clip
  std::vector<float> error;          // ik_error.npy
  std::vector<std::uint8_t> status;  // ik_status.npy
};

Skeleton skeleton_of(const ClipKind& kind) {
  if (kind.skeleton.empty()) return default_human();
  Skeleton s = read_bvh(kind.skeleton).skeleton;
  scale_skeleton(s, kind.units);
  return s;
}

// Runs retarget --ik on the built-in demonstrations against objects in front of the shoulder of
// two actors (one turned), and returns the first kClipsPerKind clips it wrote as BVH.
std::vector<WrittenClip> write_clips(const ClipKind& kind, const fs::path& dir) {
  const Skeleton skeleton = skeleton_of(kind);
  const auto names = known_arm_chain(skeleton, false);
  REQUIRE(names);
  ChainModel chain = make_chain(skeleton, "test", names->first, names->second);
  apply_default_limits(chain, skeleton);
  follow_body_pose(chain, skeleton,
                   kind.body_frame ? motion_frame(skeleton, read_bvh(kind.skeleton).motion, "test",
                                                  *kind.body_frame)
                                   : natural_body_pose(skeleton));
  const double reach = chain_reach(chain);
  TargetSet targets;
  for (const Actor& actor :
       {Actor{{0.0, 1.0, 0.0}, {1.0, 0.0, 0.0, 0.0}},
        Actor{{0.5, 0.95, -0.3}, glm::angleAxis(0.7, glm::dvec3(0.0, 1.0, 0.0))}}) {
    const glm::dvec3 shoulder(chain_base(chain, actor) * glm::dvec4(chain.dofs[0].offset, 1.0));
    for (const glm::dvec3& at : {glm::dvec3(-0.3, -0.3, 0.7), glm::dvec3(0.0, 0.0, 0.8)}) {
      Target target;
      target.object.position = shoulder + actor.root_orientation * at * reach;
      target.actor = actor;
      targets.targets.push_back(target);
    }
  }
  const fs::path out = dir / kind.name;
  std::vector<std::string> args{
      "retarget",
      "--demos",
      write_text(dir / (kind.name + "-demos.json"), demos_json(default_demos()).dump()).string(),
      "--targets",
      write_text(dir / (kind.name + "-targets.json"), targets_json(targets).dump()).string(),
      "--ik",
      "--bvh",
      std::to_string(kClipsPerKind),
      "--backend",
      "cpu",
      "--out",
      out.string()};
  if (!kind.skeleton.empty()) {
    args.insert(args.end(), {"--skeleton", kind.skeleton.string(), "--skeleton-units",
                             std::to_string(kind.units)});
  }
  if (kind.body_frame) args.insert(args.end(), {"--body-frame", std::to_string(*kind.body_frame)});
  const CliRun run = run_cli(args);
  INFO(run.output);
  REQUIRE(run.exit_code == 0);

  const nlohmann::json clips = nlohmann::json::parse(read_text(out / "clips.json"));
  const NpyArray hand = read_npy(out / "hand.npy"), error = read_npy(out / "ik_error.npy"),
                 status = read_npy(out / "ik_status.npy");
  std::vector<WrittenClip> written;
  for (const nlohmann::json& clip : clips["clips"]) {
    if (!clip.contains("bvh")) continue;
    WrittenClip w{out / clip["bvh"].get<std::string>(), names->second, {}, {}, {}};
    const std::uint64_t first = clip["frame_offset"], count = clip["frame_count"];
    for (std::uint64_t f = first; f < first + count; ++f) {
      w.hand.emplace_back(hand.floats()[f * 3], hand.floats()[f * 3 + 1], hand.floats()[f * 3 + 2]);
      w.error.push_back(error.floats()[f]);
      w.status.push_back(status.bytes()[f]);
    }
    written.push_back(std::move(w));
  }
  REQUIRE(written.size() == kClipsPerKind);
  return written;
}

// Every kind of BVH massreach writes: the built-in human (collars and wrists with two rotation
// channels, knees with one), the CMU take's skeleton, Boxing_Toes' skeleton, and the CMU skeleton
// with its body posed from a frame of the take (spine and collar turned above the arm).
std::vector<WrittenClip> all_kinds(const fs::path& dir) {
  const std::vector<ClipKind> kinds{
      {"human", {}, 1.0, std::nullopt},
      {"cmu", kBvhDir / "01_01.bvh", 0.056444, std::nullopt},
      {"boxing", kBvhDir / "Boxing_Toes.bvh", 0.01, std::nullopt},
      {"cmu-frame", kBvhDir / "01_01.bvh", 0.056444, 200},
  };
  std::vector<WrittenClip> all;
  for (const ClipKind& kind : kinds) {
    INFO(kind.name);
    for (WrittenClip& clip : write_clips(kind, dir)) all.push_back(std::move(clip));
  }
  return all;
}

// The importer's effector track against hand.npy: within kImportTolerance on converged frames,
// and no farther than the IK's own error (plus that) on any frame; most frames converge.
void check_track(const WrittenClip& clip, const std::vector<glm::dvec3>& track) {
  INFO(clip.bvh);
  REQUIRE(track.size() == clip.hand.size());
  double worst_converged = 0.0, worst_excess = 0.0;
  std::size_t converged = 0;
  for (std::size_t f = 0; f < track.size(); ++f) {
    const double d = glm::length(track[f] - clip.hand[f]);
    worst_excess = std::max(worst_excess, d - static_cast<double>(clip.error[f]));
    if (clip.status[f] == 0) {
      ++converged;
      worst_converged = std::max(worst_converged, d);
    }
  }
  INFO(converged << " of " << track.size() << " frames converged");
  CHECK(converged * 2 > track.size());
  CHECK(worst_converged < kImportTolerance);
  CHECK(worst_excess < kImportTolerance);
}

// What `assimp dump` makes of a BVH: the node tree with rest transforms, and per animated node its
// position and rotation keys. World positions per frame follow from them as assimp's own scene
// graph composes them.
class AssimpScene {
 public:
  explicit AssimpScene(const fs::path& bvh) {
    const TempDir scratch;
    const fs::path xml = scratch / "dump.assxml";
    const ShellResult dump =
        run_shell("assimp dump " + shell_quote(bvh.string()) + " " + shell_quote(xml.string()));
    if (dump.status != 0) throw std::runtime_error("assimp dump failed:\n" + dump.output);
    parse(read_text(xml));
  }

  // World position of node `name` at key `frame`.
  glm::dvec3 position(const std::string& name, std::size_t frame) const {
    glm::dmat4 world(1.0);
    for (int n = find(name); n >= 0; n = nodes_[n].parent) world = local(nodes_[n], frame) * world;
    return glm::dvec3(world[3]);
  }

 private:
  struct Node {
    std::string name;
    int parent = -1;
    glm::dmat4 rest{1.0};
    std::vector<glm::dvec3> positions;
    std::vector<glm::dquat> rotations;
  };

  int find(const std::string& name) const {
    for (std::size_t n = 0; n < nodes_.size(); ++n) {
      if (nodes_[n].name == name) return static_cast<int>(n);
    }
    throw std::runtime_error("assimp has no node " + name);
  }

  static glm::dmat4 local(const Node& node, std::size_t frame) {
    if (node.positions.empty() && node.rotations.empty()) return node.rest;
    // A constant channel has one key.
    const glm::dvec3 p = node.positions[std::min(frame, node.positions.size() - 1)];
    const glm::dquat q = node.rotations[std::min(frame, node.rotations.size() - 1)];
    return glm::translate(glm::dmat4(1.0), p) * glm::mat4_cast(q);
  }

  static std::string quoted(const std::string& line) {
    const std::size_t a = line.find('"'), b = line.find('"', a + 1);
    return line.substr(a + 1, b - a - 1);
  }

  // The dump is one element per line; numbers follow on the lines after their opening tag.
  void parse(const std::string& text) {
    std::istringstream in(text);
    std::string line;
    std::vector<int> open;  // the nodes whose elements enclose this line
    Node* animated = nullptr;
    while (std::getline(in, line)) {
      if (line.find("<Node name=") != std::string::npos) {
        nodes_.push_back({quoted(line), open.empty() ? -1 : open.back(), glm::dmat4(1.0), {}, {}});
        open.push_back(static_cast<int>(nodes_.size()) - 1);
      } else if (line.find("</Node>") != std::string::npos) {
        open.pop_back();
      } else if (line.find("<Matrix4>") != std::string::npos && !open.empty()) {
        glm::dmat4& m = nodes_[open.back()].rest;
        for (int row = 0; row < 4; ++row) {
          for (int col = 0; col < 4; ++col) in >> m[col][row];
        }
      } else if (line.find("<NodeAnim node=") != std::string::npos) {
        animated = &nodes_[find(quoted(line))];
      } else if (line.find("<PositionKey ") != std::string::npos && animated != nullptr) {
        glm::dvec3 p;
        in >> p.x >> p.y >> p.z;
        animated->positions.push_back(p);
      } else if (line.find("<RotationKey ") != std::string::npos && animated != nullptr) {
        glm::dquat q;
        in >> q.x >> q.y >> q.z >> q.w;  // assimp's dump writes x y z w
        animated->rotations.push_back(q);
      }
    }
  }

  std::vector<Node> nodes_;
};

// assimp names an end site's node EndSite_PARENT.
std::string assimp_node(const std::string& joint) {
  const std::string suffix = "_end";
  if (joint.size() > suffix.size() && joint.ends_with(suffix)) {
    return "EndSite_" + joint.substr(0, joint.size() - suffix.size());
  }
  return joint;
}

}  // namespace

TEST_CASE("Blender imports every kind of BVH clip with the effector on hand.npy",
          "[cpu][bvh][blender]") {
  if (!have_command("blender")) {
    WARN("blender (Debian's blender package) is not installed: clips not imported in Blender");
    return;
  }
  TempDir dir;
  const std::vector<WrittenClip> clips = all_kinds(dir.path());
  // One Blender start for every file: it takes seconds to start.
  const fs::path json = dir / "blender.json";
  std::string command =
      "blender -b --factory-startup -noaudio --python-exit-code 1 --python " +
      shell_quote(std::string(MASSREACH_SOURCE_DIR) + "/scripts/blender_effector.py") + " -- " +
      shell_quote(json.string());
  for (const WrittenClip& clip : clips) {
    command += ' ';
    command += shell_quote(clip.bvh.string());
    command += ' ';
    command += shell_quote(clip.effector);
  }
  const ShellResult blender = run_shell(command);
  INFO(blender.output);
  REQUIRE(blender.status == 0);
  const nlohmann::json tracks = nlohmann::json::parse(read_text(json));
  REQUIRE(tracks["files"].size() == clips.size());
  for (std::size_t i = 0; i < clips.size(); ++i) {
    std::vector<glm::dvec3> track;
    for (const nlohmann::json& p : tracks["files"][i]["positions"]) {
      track.emplace_back(p[0].get<double>(), p[1].get<double>(), p[2].get<double>());
    }
    check_track(clips[i], track);
  }
}

TEST_CASE("assimp reads every kind of BVH clip with the effector on hand.npy", "[cpu][bvh]") {
  if (!have_command("assimp")) {
    WARN("assimp (Debian assimp-utils) is not installed: clips not opened in assimp");
    return;
  }
  TempDir dir;
  for (const WrittenClip& clip : all_kinds(dir.path())) {
    const AssimpScene scene(clip.bvh);
    std::vector<glm::dvec3> track;
    for (std::size_t f = 0; f < clip.hand.size(); ++f) {
      track.push_back(scene.position(assimp_node(clip.effector), f));
    }
    check_track(clip, track);
  }
}
