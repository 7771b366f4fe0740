// End to end with --ik: the massreach binary's joint angles, IK errors and statuses, the BVH clips
// it writes and how assimp and read_bvh read them back, a real motion-capture skeleton, and bad
// skeletons and chains refused before any output exists.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <set>
#include <span>
#include <string>
#include <vector>

#include <catch2/catch.hpp>
#include <glm/gtc/quaternion.hpp>
#include <nlohmann/json.hpp>

#include "massreach/body_pose.hpp"
#include "massreach/defaults.hpp"
#include "massreach/ik.hpp"
#include "massreach/io.hpp"
#include "massreach/plan.hpp"
#include "massreach/skeleton.hpp"
#include "pose_job.hpp"
#include "support.hpp"

using namespace massreach;
using namespace massreach::test;
using Catch::Matchers::Contains;
namespace fs = std::filesystem;

namespace {

constexpr double kDegrees = 180.0 / 3.14159265358979323846;
const fs::path kCmuFile = kBvhDir / "01_01.bvh";
constexpr double kCmuUnits = 0.056444;  // metres per unit of the CMU takes (DESIGN.md s.4)

nlohmann::json read_json(const fs::path& path) {
  return nlohmann::json::parse(read_text(path));
}

// The chain the CLI picks for a skeleton, with the limits it applies.
ChainModel default_chain(const Skeleton& skeleton, const std::string& base,
                         const std::string& effector) {
  ChainModel chain = make_chain(skeleton, "test", base, effector);
  apply_default_limits(chain, skeleton);
  return chain;
}

// World positions of the skeleton's joints with the chain at its rest posture and `actor` placing
// the root, by FK of the whole skeleton rather than through the chain. Actor and FK agree on the
// root only where its offset is zero, as in every skeleton here.
std::vector<glm::dvec3> rest_joints(const Skeleton& skeleton, const ChainModel& chain,
                                    const Actor& actor) {
  REQUIRE(skeleton.joints.front().offset == glm::dvec3(0.0));
  std::vector<double> pose(skeleton.channel_count, 0.0);
  for (const ChainDof& dof : chain.dofs) pose[dof.channel] = dof.rest * kDegrees;
  const glm::dmat4 root = actor_root(actor.root_position, actor.root_orientation);
  std::vector<glm::dvec3> world;
  for (const glm::dmat4& m : forward_kinematics(skeleton, pose)) world.emplace_back(root * m[3]);
  return world;
}

glm::dvec3 rest_hand(const Skeleton& skeleton, const ChainModel& chain, const Actor& actor) {
  return rest_joints(skeleton, chain, actor)[chain.effector_joint];
}

struct IkResult {
  nlohmann::json clips;
  NpyArray hand, joints, ik_error, ik_status;
  std::vector<ResultClip> rows;
};

// Reads a result directory and checks what holds for every IK result: shapes and types, statuses
// 0..3, finite errors, and per-clip columns (clip_*.npy) that match the arrays (the largest joint
// step: between consecutive frames of the clip, not across clips).
IkResult read_ik_result(const fs::path& out, const ChainModel& chain) {
  IkResult r{read_json(out / "clips.json"),   read_npy(out / "hand.npy"),
             read_npy(out / "joints.npy"),    read_npy(out / "ik_error.npy"),
             read_npy(out / "ik_status.npy"), read_result_clips(out)};
  const std::uint64_t points = r.clips["job"]["point_count"];
  const std::uint64_t dofs = chain.dofs.size();
  nlohmann::json dof_names = nlohmann::json::array();
  for (const ChainDof& d : chain.dofs) dof_names.push_back(d.name);
  CHECK(r.clips["job"]["dofs"] == dof_names);
  REQUIRE(r.hand.shape == std::vector<std::uint64_t>{points, 3});
  REQUIRE(r.joints.type == NpyType::Float32);
  REQUIRE(r.joints.shape == std::vector<std::uint64_t>{points, dofs});
  REQUIRE(r.ik_error.type == NpyType::Float32);
  REQUIRE(r.ik_error.shape == std::vector<std::uint64_t>{points});
  REQUIRE(r.ik_status.type == NpyType::UInt8);
  REQUIRE(r.ik_status.shape == std::vector<std::uint64_t>{points});
  const auto joints = r.joints.floats();
  CHECK(std::all_of(joints.begin(), joints.end(), [](float v) { return std::isfinite(v); }));

  std::uint64_t covered = 0;
  for (const ResultClip& clip : r.rows) {
    const std::uint64_t first = clip.frame_offset, count = clip.frame_count;
    REQUIRE(first == covered);
    REQUIRE(first + count <= points);
    covered += count;
    std::uint64_t counts[4] = {0, 0, 0, 0};
    float max_error = 0.0f, max_step = 0.0f;
    for (std::uint64_t f = first; f < first + count; ++f) {
      const float error = r.ik_error.floats()[f];
      const std::uint8_t status = r.ik_status.bytes()[f];
      REQUIRE(std::isfinite(error));
      REQUIRE(error >= 0.0f);
      REQUIRE(status <= 3);
      ++counts[status];
      max_error = std::max(max_error, error);
      for (std::uint64_t k = 0; f > first && k < dofs; ++k) {
        max_step = std::max(max_step, std::abs(joints[f * dofs + k] - joints[(f - 1) * dofs + k]));
      }
    }
    for (int s = 0; s < 4; ++s) CHECK(clip.ik_counts[s] == counts[s]);
    CHECK(clip.ik_max_error == max_error);
    CHECK(clip.max_joint_step == max_step);
  }
  CHECK(covered == points);
  return r;
}

// The clips clips.json's job.bvh names have BVH files, the others none, and bvh/ holds nothing
// else.
std::vector<std::uint64_t> bvh_clips(const fs::path& out, const IkResult& r) {
  std::vector<std::uint64_t> named;
  std::set<std::string> expected;
  for (const ResultClip& clip : r.rows) {
    if (clip.bvh.empty()) continue;
    named.push_back(clip.index);
    expected.insert(clip.bvh);
  }
  std::set<std::string> present;
  for (const auto& entry : fs::directory_iterator(out / "bvh")) {
    present.insert("bvh/" + entry.path().filename().string());
  }
  CHECK(present == expected);
  return named;
}

// Other programs open the clip as the skeleton it was written for, with one key per frame.
void check_assimp_opens(const fs::path& bvh, const Skeleton& skeleton, std::uint64_t frames) {
  if (!have_command("assimp")) {
    WARN("assimp (Debian assimp-utils) is not installed: BVH clips not opened elsewhere");
    return;
  }
  INFO(bvh);
  const AssimpView v = assimp_view(bvh);
  // assimp, like read_bvh, makes a node of every end site.
  CHECK(v.nodes == static_cast<long>(skeleton.joints.size()));
  CHECK(v.animations == 1);
  CHECK(v.keys == static_cast<long>(frames));
}

// Where each channel of `skeleton` sits in `written`, the same skeleton as a clip writes it: every
// joint keeps its channels in its order, and one with any rotation channel has all three, the
// axes it lacks after its own. Those added channels are marked in `added`.
std::vector<std::uint32_t> written_channels(const Skeleton& skeleton, const Skeleton& written,
                                            std::vector<bool>& added) {
  REQUIRE(written.joints.size() == skeleton.joints.size());
  std::vector<std::uint32_t> at(skeleton.channel_count);
  added.assign(written.channel_count, false);
  for (std::size_t j = 0; j < skeleton.joints.size(); ++j) {
    const Joint& own = skeleton.joints[j];
    const Joint& out = written.joints[j];
    INFO(own.name);
    REQUIRE(out.name == own.name);
    REQUIRE(out.channels.size() >= own.channels.size());
    CHECK(std::equal(own.channels.begin(), own.channels.end(), out.channels.begin()));
    const auto rotations = [](const Joint& joint) {
      return std::count_if(joint.channels.begin(), joint.channels.end(),
                           [](Channel ch) { return ch >= Channel::Xrotation; });
    };
    CHECK(rotations(out) == (rotations(own) > 0 ? 3 : 0));
    for (std::size_t k = 0; k < out.channels.size(); ++k) {
      if (k < own.channels.size()) {
        at[own.first_channel + k] = out.first_channel + static_cast<std::uint32_t>(k);
      } else {
        added[out.first_channel + k] = true;
      }
    }
  }
  return at;
}

// The clip's BVH file opens in assimp, and read_bvh gives back its frames: the chain's channels
// hold joints.npy in degrees, the root's place the skeleton at the actor, every other channel holds
// `body_pose` (added rotation axes zero), and the effector (by FK of the frame) sits on the hand
// target as closely as the IK solved.
void check_clip_bvh(const fs::path& out, const IkResult& r, std::uint64_t c,
                    const Skeleton& skeleton, const ChainModel& chain, const Actor& actor,
                    const std::vector<double>& body_pose) {
  const ResultClip& clip = r.rows[c];
  const std::uint64_t first = clip.frame_offset, frames = clip.frame_count;
  const fs::path path = out / clip.bvh;
  INFO(path);
  check_assimp_opens(path, skeleton, frames);

  const BvhFile back = read_bvh(path);
  std::vector<bool> added;
  const std::vector<std::uint32_t> at = written_channels(skeleton, back.skeleton, added);
  REQUIRE(back.motion.frame_count == frames);
  CHECK(back.motion.frame_time == Approx(clip.frame_time).epsilon(1e-9));
  const Joint& root = skeleton.joints.front();
  const glm::dmat4 actor_world = actor_root(actor.root_position, actor.root_orientation);
  const std::size_t dofs = chain.dofs.size();
  double max_dof = 0.0, max_other = 0.0, max_added = 0.0, max_root = 0.0, max_effector_excess = 0.0;
  const std::uint32_t width = back.skeleton.channel_count;
  for (std::uint64_t f = 0; f < frames; ++f) {
    const std::vector<double> values(
        back.motion.values.begin() + static_cast<std::ptrdiff_t>(f * width),
        back.motion.values.begin() + static_cast<std::ptrdiff_t>((f + 1) * width));
    std::vector<bool> checked(skeleton.channel_count, false);
    for (std::size_t k = 0; k < dofs; ++k) {
      const std::uint32_t ch = chain.dofs[k].channel;
      max_dof = std::max(
          max_dof,
          std::abs(values[at[ch]] -
                   static_cast<double>(r.joints.floats()[(first + f) * dofs + k]) * kDegrees));
      checked[ch] = true;
    }
    // The root's channels are checked through FK below, whatever their order.
    for (std::size_t ch = root.first_channel; ch < root.first_channel + root.channels.size();
         ++ch) {
      checked[ch] = true;
    }
    for (std::uint32_t ch = 0; ch < skeleton.channel_count; ++ch) {
      if (!checked[ch]) max_other = std::max(max_other, std::abs(values[at[ch]] - body_pose[ch]));
    }
    // Past the root (first in the frame, turned by the actor), added axes hold zero.
    for (std::size_t ch = back.skeleton.joints.front().channels.size(); ch < width; ++ch) {
      if (added[ch]) max_added = std::max(max_added, std::abs(values[ch]));
    }
    const std::vector<glm::dmat4> world = forward_kinematics(back.skeleton, values);
    for (int col = 0; col < 4; ++col) {
      for (int row = 0; row < 3; ++row) {
        max_root = std::max(max_root, std::abs(world[0][col][row] - actor_world[col][row]));
      }
    }
    const glm::dvec3 effector(world[chain.effector_joint][3]);
    const glm::dvec3 target(r.hand.floats()[(first + f) * 3], r.hand.floats()[(first + f) * 3 + 1],
                            r.hand.floats()[(first + f) * 3 + 2]);
    max_effector_excess = std::max(max_effector_excess,
                                   glm::length(effector - target) - r.ik_error.floats()[first + f]);
  }
  // BVH prints nine significant digits: angles under 360 degrees come back within 1e-6, zeros
  // exactly, and the root's rotation and position within about 1e-8.
  CHECK(max_dof < 1e-5);
  CHECK(max_other < 1e-6);
  CHECK(max_added == 0.0);
  CHECK(max_root < 1e-7);
  // Beyond the solver's own error: float joint angles and printed digits, well under 1e-5 m.
  CHECK(max_effector_excess < 1e-5);
}

// A run massreach refuses as bad input (exit 2) with a message holding every part, before it
// creates the result directory or its staging copy.
void check_refused(const std::vector<std::string>& args, const fs::path& out,
                   const std::vector<std::string>& message_parts) {
  const CliRun run = run_cli(args);
  INFO(run.output);
  CHECK(run.exit_code == 2);
  for (const std::string& part : message_parts) CHECK_THAT(run.output, Contains(part));
  CHECK_FALSE(fs::exists(out));
  CHECK_FALSE(fs::exists(fs::path(out.string() + ".partial")));
}

std::size_t line_count(const std::string& text) {
  return static_cast<std::size_t>(std::count(text.begin(), text.end(), '\n'));
}

}  // namespace

TEST_CASE(
    "retarget --ik on the built-in job: arrays, and BVH clips assimp opens and read_bvh "
    "reads back as the joint angles",
    "[cpu][cli][ik]") {
  TempDir dir;
  const fs::path out = dir / "out";
  const CliRun run =
      run_cli({"retarget", "--ik", "--bvh", "3", "--backend", "cpu", "--out", out.string()});
  INFO(run.output);
  REQUIRE(run.exit_code == 0);

  const Skeleton human = default_human();
  const ChainModel chain = default_chain(human, "RightArm", "RightHand_end");
  REQUIRE(chain.dofs.size() == 7);
  const IkResult r = read_ik_result(out, chain);
  CHECK(r.rows.size() == default_demos().demos.size() * default_targets().targets.size());
  REQUIRE(bvh_clips(out, r) == std::vector<std::uint64_t>{0, 1, 2});

  // The built-in targets' actor stands at the origin, upright: its pelvis is the root.
  const Actor actor{{0.0, kDefaultHumanPelvisHeight, 0.0}, {1.0, 0.0, 0.0, 0.0}};
  const std::vector<double> pose = natural_body_pose(human);
  for (std::uint64_t c = 0; c < 3; ++c) check_clip_bvh(out, r, c, human, chain, actor, pose);
}

TEST_CASE("retarget --ik drives the CMU motion-capture skeleton through the CLI",
          "[cpu][cli][ik]") {
  Skeleton cmu = read_bvh(kCmuFile).skeleton;
  scale_skeleton(cmu, kCmuUnits);
  const ChainModel chain = default_chain(cmu, "RightArm", "RightHand");
  const double reach = chain_reach(chain);
  // Two actors, hips at about standing height: one as the figure was captured, facing +Z with
  // its right arm along -X, and one elsewhere, turned to face about -X.
  const std::vector<Actor> actors{
      {{0.0, 0.95, 0.0}, {1.0, 0.0, 0.0, 0.0}},
      {{1.5, 0.9, -0.5}, glm::angleAxis(-1.4, glm::normalize(glm::dvec3(0.1, 1.0, 0.0)))}};
  const auto shoulder_of = [&](const Actor& a) {
    return rest_joints(cmu, chain, a)[chain.dofs.front().joint];
  };

  // Demonstrations recorded by the first actor: minimum-jerk reaches from its rest hand to
  // objects in front of its shoulder, bowed upward on the way.
  DemoSet demos;
  const glm::dvec3 shoulder = shoulder_of(actors[0]), start = rest_hand(cmu, chain, actors[0]);
  for (const glm::dvec3& at : {glm::dvec3(-0.2, -0.2, 0.75), glm::dvec3(0.1, 0.1, 0.7)}) {
    Demo demo;
    demo.name = "cmu-reach-" + std::to_string(demos.demos.size());
    demo.shoulder = shoulder;
    demo.object.position = shoulder + at * reach;
    for (int i = 0; i <= 120; ++i) {
      const double u = i / 120.0, s = u * u * u * (10.0 - 15.0 * u + 6.0 * u * u);
      demo.time.push_back(u);
      demo.hand.push_back(start + (demo.object.position - start) * s +
                          glm::dvec3(0.0, 0.05 * reach * 16.0 * u * u * (1 - u) * (1 - u), 0.0));
    }
    demos.demos.push_back(demo);
  }
  // Targets within 0.7 to 0.82 of the arm's reach of each actor's shoulder, with only the actor
  // given: the CLI takes shoulder and start hand from the skeleton's FK.
  TargetSet targets;
  for (const Actor& actor : actors) {
    for (const glm::dvec3& at : {glm::dvec3(-0.3, -0.3, 0.7), glm::dvec3(0.0, 0.0, 0.8),
                                 glm::dvec3(0.2, -0.4, 0.6), glm::dvec3(-0.5, 0.1, 0.5)}) {
      Target target;
      target.object.position = shoulder_of(actor) + actor.root_orientation * at * reach;
      target.actor = actor;
      targets.targets.push_back(target);
    }
  }

  TempDir dir;
  const fs::path out = dir / "out";
  const CliRun run = run_cli(
      {"retarget", "--demos", write_text(dir / "demos.json", demos_json(demos).dump()).string(),
       "--targets", write_text(dir / "targets.json", targets_json(targets).dump()).string(), "--ik",
       "--skeleton", kCmuFile.string(), "--skeleton-units", std::to_string(kCmuUnits), "--bvh",
       "all", "--backend", "cpu", "--out", out.string()});
  INFO(run.output);
  REQUIRE(run.exit_code == 0);
  CHECK_THAT(run.output, Contains("chain RightArm -> RightHand, " +
                                  std::to_string(chain.dofs.size()) + " DOFs"));

  const IkResult r = read_ik_result(out, chain);
  const std::uint64_t clips = demos.demos.size() * targets.targets.size();
  REQUIRE(r.rows.size() == clips);
  const auto statuses = r.ik_status.bytes();
  const std::size_t converged =
      static_cast<std::size_t>(std::count(statuses.begin(), statuses.end(), std::uint8_t{0}));
  const std::size_t unreachable =
      static_cast<std::size_t>(std::count(statuses.begin(), statuses.end(), std::uint8_t{2}));
  INFO(converged << " of " << statuses.size() << " frames converged");
  // Every object and the whole replayed path lie well inside the reach and the default limits,
  // and each frame starts from the last one's solution, so all frames converge today. 99% leaves
  // room for a solver change that lets a frame grazing a limit stop short; none may be out of
  // reach.
  CHECK(converged * 100 >= statuses.size() * 99);
  CHECK(unreachable == 0);

  REQUIRE(bvh_clips(out, r).size() == clips);
  for (std::uint64_t c = 0; c < clips; ++c) {
    const ResultClip& clip = r.rows[c];
    const Actor& actor = actors[clip.target / 4];
    check_clip_bvh(out, r, c, cmu, chain, actor, natural_body_pose(cmu));
    // Object-hand (the default): each clip starts at its own actor's rest hand.
    const std::uint64_t first = clip.frame_offset;
    const glm::dvec3 hand = rest_hand(cmu, chain, actor);
    for (int k = 0; k < 3; ++k) {
      CHECK(r.hand.floats()[first * 3 + k] == Approx(hand[k]).margin(1e-6));
    }
  }
}

TEST_CASE("retarget --ik refuses bad skeletons, chains and limits before writing anything",
          "[cpu][cli][ik]") {
  TempDir dir;
  const fs::path out = dir / "out";
  const Skeleton human = default_human();
  // The built-in human as a BVH file: its hierarchy, then the motion section built here.
  write_bvh(dir / "human.bvh", human,
            Motion{1.0 / 120.0, 1, std::vector<double>(human.channel_count, 0.0)});
  const std::string text = read_text(dir / "human.bvh");
  const std::string hierarchy = text.substr(0, text.find("MOTION\n"));
  const std::size_t motion_line = line_count(hierarchy) + 1;
  const auto row = [&](std::size_t values, const std::string& first = "0") {
    std::string r = first;
    for (std::size_t i = 1; i < values; ++i) r += " 0.5";
    return r + "\n";
  };
  const std::string two_rows = row(human.channel_count) + row(human.channel_count);
  const auto with_motion = [&](const std::string& head, const std::string& frames,
                               const std::string& rows) {
    return head + "MOTION\nFrames: " + frames + "\nFrame Time: 0.01\n" + rows;
  };
  const auto args = [&](const fs::path& skeleton, const std::vector<std::string>& extra = {}) {
    std::vector<std::string> a{"retarget",  "--ik", "--skeleton", skeleton.string(),
                               "--backend", "cpu",  "--out",      out.string()};
    a.insert(a.end(), extra.begin(), extra.end());
    return a;
  };

  // Unbroken, the file runs: what the cases below break is all that is wrong with them.
  const fs::path good = write_text(dir / "good.bvh", with_motion(hierarchy, "2", two_rows));
  {
    const CliRun run = run_cli(args(good, {"--bvh", "1"}));
    INFO(run.output);
    REQUIRE(run.exit_code == 0);
    fs::remove_all(out);
  }

  SECTION("skeleton files") {
    struct Bad {
      const char* name;
      std::string text;
      std::size_t line;
      std::string what;
    };
    const std::string cut =
        hierarchy.substr(0, hierarchy.rfind('\n', hierarchy.find("JOINT RightArm")) + 1);
    const std::vector<Bad> cases{
        {"truncated.bvh", cut, line_count(cut), "truncated"},
        {"braces.bvh", with_motion(hierarchy + "}\n", "2", two_rows), motion_line,
         "unbalanced braces"},
        {"short-row.bvh",
         with_motion(hierarchy, "2", row(human.channel_count) + row(human.channel_count - 1)),
         motion_line + 4,
         "frame 1 has " + std::to_string(human.channel_count - 1) + " values, expected " +
             std::to_string(human.channel_count)},
        {"nan.bvh",
         with_motion(hierarchy, "2", row(human.channel_count) + row(human.channel_count, "nan")),
         motion_line + 4, "not finite"},
        {"frames.bvh", with_motion(hierarchy, "3", two_rows), motion_line + 1,
         "Frames: claims 3 frames but the file holds 2"},
    };
    for (const Bad& bad : cases) {
      INFO(bad.name);
      const fs::path path = write_text(dir / bad.name, bad.text);
      check_refused(args(path), out,
                    {path.string() + ": line " + std::to_string(bad.line), bad.what});
    }
  }
  SECTION("chains") {
    check_refused(args(good, {"--chain", "RightArm:RightHnd"}), out,
                  {good.string() + ": joint \"RightHnd\"", "unknown joint; nearest: RightHand"});
    check_refused(args(good, {"--chain", "LeftArm:RightHand"}), out,
                  {good.string() + ": joint \"LeftArm\"",
                   "\"LeftArm\" is not an ancestor of the effector \"RightHand\""});
  }
  SECTION("limits files") {
    const fs::path misspelt =
        write_text(dir / "misspelt.json",
                   R"({"format": "massreach.limits/1", "dofs": {"RightArm.Zrot": {"upper": 90}}})");
    check_refused(args(good, {"--limits", misspelt.string()}), out,
                  {misspelt.string() + ": dofs.RightArm.Zrot",
                   "not a DOF of this chain; nearest: RightArm.Zrotation"});
    const fs::path crossed = write_text(
        dir / "crossed.json",
        R"({"format": "massreach.limits/1", "dofs": {"RightArm.Zrotation": {"lower": 10, "upper": -10, "rest": 0}}})");
    check_refused(
        args(good, {"--limits", crossed.string()}), out,
        {crossed.string() + ": dofs.RightArm.Zrotation", "expected lower <= rest <= upper"});
  }
  SECTION("BVH clip counts") {
    for (const char* count : {"-1", " 3", "3x", ""}) {
      INFO("--bvh '" << count << "'");
      check_refused(args(good, {"--bvh", count}), out, {"--bvh", "expected all or a count"});
    }
  }
}

TEST_CASE(
    "through the CLI, object-hand clips start at the actor's hand, object-shoulder ones "
    "mostly do not (DESIGN.md s.1)",
    "[cpu][cli][ik]") {
  const Skeleton human = default_human();
  const ChainModel chain = default_chain(human, "RightArm", "RightHand_end");
  const TargetSet targets = default_targets();
  TempDir dir;
  for (const char* frame : {"object-hand", "object-shoulder"}) {
    INFO(frame);
    const fs::path out = dir / frame;
    const CliRun run =
        run_cli({"retarget", "--frame", frame, "--backend", "cpu", "--out", out.string()});
    INFO(run.output);
    REQUIRE(run.exit_code == 0);
    const std::vector<ResultClip> clips = read_result_clips(out);
    const NpyArray hand = read_npy(out / "hand.npy");
    double max_gap = 0.0;
    std::size_t gapped = 0;
    for (const ResultClip& clip : clips) {
      const std::uint64_t first = clip.frame_offset;
      const glm::dvec3 rest = rest_hand(human, chain, *targets.targets[clip.target].actor);
      const auto row = hand.floats().subspan(first * 3, 3);
      const double gap = glm::length(glm::dvec3(row[0], row[1], row[2]) - rest);
      max_gap = std::max(max_gap, gap);
      gapped += gap > 0.01 ? 1 : 0;
    }
    INFO(gapped << " of " << clips.size() << " clips start over 1 cm from the hand; "
                << "largest gap " << max_gap << " m");
    if (std::string(frame) == "object-hand") {
      CHECK(max_gap <= 1e-6);
    } else {
      CHECK(gapped * 2 > clips.size());
    }
  }
}

TEST_CASE(
    "retarget --body-frame poses the body as that frame of the skeleton's take, the arm's base "
    "following it",
    "[cpu][cli][ik][body]") {
  const BvhFile take = read_bvh(kCmuFile);
  Skeleton cmu = take.skeleton;
  scale_skeleton(cmu, kCmuUnits);
  const ChainModel zero_pose = default_chain(cmu, "RightArm", "RightHand");
  const std::vector<double> frame = motion_frame(cmu, take.motion, kCmuFile.string(), 200);
  ChainModel chain = zero_pose;
  follow_body_pose(chain, cmu, frame);
  const Actor actor{{0.0, 0.95, 0.0}, glm::angleAxis(0.4, glm::dvec3(0.0, 1.0, 0.0))};
  const auto shoulder = [&](const ChainModel& c) {
    return glm::dvec3(chain_base(c, actor) * glm::dvec4(c.dofs[0].offset, 1.0));
  };
  // The take's spine and collar at that frame move the shoulder: the base had to follow.
  REQUIRE(glm::length(shoulder(chain) - shoulder(zero_pose)) > 0.01);

  TargetSet targets;
  for (const glm::dvec3& at : {glm::dvec3(-0.3, -0.3, 0.7), glm::dvec3(0.1, 0.0, 0.8)}) {
    Target target;
    target.object.position = shoulder(chain) + actor.root_orientation * at * chain_reach(chain);
    target.actor = actor;
    targets.targets.push_back(target);
  }
  TempDir dir;
  const fs::path out = dir / "out";
  const CliRun run = run_cli(
      {"retarget", "--demos",
       write_text(dir / "demos.json", demos_json(default_demos()).dump()).string(), "--targets",
       write_text(dir / "targets.json", targets_json(targets).dump()).string(), "--ik",
       "--skeleton", kCmuFile.string(), "--skeleton-units", std::to_string(kCmuUnits),
       "--body-frame", "200", "--bvh", "2", "--backend", "cpu", "--out", out.string()});
  INFO(run.output);
  REQUIRE(run.exit_code == 0);
  const IkResult r = read_ik_result(out, chain);
  REQUIRE(bvh_clips(out, r) == std::vector<std::uint64_t>{0, 1});
  for (std::uint64_t c = 0; c < 2; ++c) {
    // Every joint but the root and the arm holds frame 200; the effector lands on hand.npy.
    check_clip_bvh(out, r, c, cmu, chain, actor, frame);
    // Object-hand: the clip starts at the posed body's rest hand.
    const std::uint64_t first = r.rows[c].frame_offset;
    const glm::dvec3 hand = effector_position(chain, chain_base(chain, actor), rest_posture(chain));
    for (int k = 0; k < 3; ++k) {
      CHECK(r.hand.floats()[first * 3 + k] == Approx(hand[k]).margin(1e-6));
    }
  }
}

TEST_CASE("by default a clip's body stands naturally: the left hand hangs below the shoulder",
          "[cpu][cli][ik][body]") {
  TempDir dir;
  const fs::path out = dir / "out";
  const Skeleton human = default_human();
  write_bvh(dir / "human.bvh", human,
            Motion{1.0 / 120.0, 1, std::vector<double>(human.channel_count, 0.0)});
  // The built-in human and the same skeleton read from a file, by default and named.
  for (const std::vector<std::string>& extra : {std::vector<std::string>{},
                                                {"--skeleton", (dir / "human.bvh").string()},
                                                {"--body-pose", "natural"}}) {
    std::vector<std::string> args{"retarget",  "--ik", "--bvh", "1",
                                  "--backend", "cpu",  "--out", out.string()};
    args.insert(args.end(), extra.begin(), extra.end());
    const CliRun run = run_cli(args);
    INFO(run.output);
    REQUIRE(run.exit_code == 0);
    const BvhFile clip = read_bvh(out / "bvh" / "clip_0.bvh");
    const std::vector<double> first(clip.motion.values.begin(),
                                    clip.motion.values.begin() + clip.skeleton.channel_count);
    const std::vector<glm::dmat4> world = forward_kinematics(clip.skeleton, first);
    const auto y = [&](const char* joint) { return world[clip.skeleton.find(joint)][3].y; };
    CHECK(y("LeftHand_end") < y("LeftArm") - 0.4);
    CHECK(y("LeftFoot_end") < y("Hips") - 0.85);
    fs::remove_all(out);
  }
  // --body-pose zero keeps the T-pose: the left hand level with the shoulder.
  const CliRun run = run_cli({"retarget", "--ik", "--bvh", "1", "--body-pose", "zero", "--backend",
                              "cpu", "--out", out.string()});
  INFO(run.output);
  REQUIRE(run.exit_code == 0);
  const BvhFile clip = read_bvh(out / "bvh" / "clip_0.bvh");
  const std::vector<glm::dmat4> world = forward_kinematics(
      clip.skeleton, std::vector<double>(clip.motion.values.begin(),
                                         clip.motion.values.begin() + clip.skeleton.channel_count));
  CHECK(world[clip.skeleton.find("LeftHand_end")][3].y ==
        Approx(world[clip.skeleton.find("LeftArm")][3].y).margin(1e-9));
}

TEST_CASE("a limits file's \"body\" sets the rest posture of joints outside the chain",
          "[cpu][cli][ik][body]") {
  TempDir dir;
  const fs::path out = dir / "out";
  const auto limits = [&](const std::string& name, const std::string& body) {
    return write_text(dir / name,
                      R"({"format": "massreach.limits/1", "dofs": {}, "body": )" + body + "}")
        .string();
  };
  const CliRun run = run_cli(
      {"retarget", "--ik", "--bvh", "1", "--backend", "cpu", "--out", out.string(), "--limits",
       limits("body.json", R"({"LeftArm.Zrotation": -60, "Neck.Xrotation": 10})")});
  INFO(run.output);
  REQUIRE(run.exit_code == 0);
  const Skeleton human = default_human();
  std::vector<double> pose = natural_body_pose(human);
  const auto channel = [&](const Skeleton& s, const char* joint, std::size_t k) {
    return s.joints[s.find(joint)].first_channel + k;
  };
  pose[channel(human, "LeftArm", 0)] = -60.0;  // Z Y X
  pose[channel(human, "Neck", 1)] = 10.0;      // Z X Y
  const BvhFile clip = read_bvh(out / "bvh" / "clip_0.bvh");
  std::vector<bool> added;
  const std::vector<std::uint32_t> at = written_channels(human, clip.skeleton, added);
  CHECK(clip.motion.values[at[channel(human, "LeftArm", 0)]] == -60.0);
  CHECK(clip.motion.values[at[channel(human, "Neck", 1)]] == 10.0);
  // The rest of the left arm keeps the natural pose.
  CHECK(clip.motion.values[at[channel(human, "LeftArm", 1)]] ==
        Approx(pose[channel(human, "LeftArm", 1)]).margin(1e-6));
  fs::remove_all(out);

  for (const auto& [body, message] :
       {std::pair{R"({"RightArm.Zrotation": 10})", "body.RightArm.Zrotation: a DOF of the chain"},
        std::pair{R"({"Nek.Xrotation": 10})", "body.Nek.Xrotation: expected JOINT.CHANNEL"},
        std::pair{R"({"Hips.Zrotation": 10})", "the root's channels are the actor's"},
        std::pair{R"({"Hips.Xposition": 1})", "joint Hips has no rotation channel Xposition"},
        std::pair{R"({"LeftCollar.Xrotation": 5})",
                  "joint LeftCollar has no rotation channel Xrotation"}}) {
    const std::string file = limits("bad.json", body);
    check_refused({"retarget", "--ik", "--backend", "cpu", "--out", out.string(), "--limits", file},
                  out, {file, message});
  }
}

TEST_CASE("retarget --elbow out moves the elbow out, keeps the hand, and verify remakes the job",
          "[cpu][cli][ik]") {
  TempDir dir;
  const auto retarget = [&](const fs::path& out, const std::vector<std::string>& extra) {
    std::vector<std::string> a{"retarget",  "--ik", "--bvh", "0",
                               "--backend", "cpu",  "--out", out.string()};
    a.insert(a.end(), extra.begin(), extra.end());
    const CliRun run = run_cli(a);
    INFO(run.output);
    REQUIRE(run.exit_code == 0);
    return run;
  };
  const fs::path plain = dir / "plain", out = dir / "out";
  retarget(plain, {});
  const CliRun hinted = retarget(out, {"--elbow", "out", "--elbow-weight", "4", "--verify"});
  CHECK_THAT(hinted.output, Contains("verify:   ok"));
  // The hint is part of the job: recorded, so that `massreach verify DIR` makes the same one.
  const nlohmann::json recorded = read_json(out / "clips.json")["job"];
  CHECK(recorded["elbow"] == "out");
  CHECK(recorded["ik_settings"]["elbow_weight"] == 4.0);
  CHECK(read_json(plain / "clips.json")["job"]["elbow"].is_null());
  const CliRun verify = run_cli({"verify", out.string()});
  INFO(verify.output);
  CHECK(verify.exit_code == 0);

  // The same job as the CLI made it, for the chain and each target's base.
  JobSpec spec;
  spec.ik = true;
  const PreparedJob job = prepare_job(spec);
  const ChainModel& chain = *job.chain;
  const std::uint32_t elbow = make_elbow_hint(chain, "out").dof;
  const IkResult a = read_ik_result(plain, chain), b = read_ik_result(out, chain);
  const std::size_t dofs = chain.dofs.size();
  const auto qa = a.joints.floats(), qb = b.joints.floats();
  const auto sa = a.ik_status.bytes(), sb = b.ik_status.bytes();
  const auto hand = b.hand.floats();
  std::size_t both = 0, farther = 0;
  double gain = 0.0, worst_hand = 0.0;
  for (const ResultClip& clip : b.rows) {
    const glm::dmat4& base = job.plan.ik->target_base[clip.target];
    for (std::uint64_t p = clip.frame_offset; p < clip.frame_offset + clip.frame_count; ++p) {
      if (sa[p] != 0 || sb[p] != 0) continue;
      std::vector<double> pa(qa.begin() + p * dofs, qa.begin() + (p + 1) * dofs);
      std::vector<double> pb(qb.begin() + p * dofs, qb.begin() + (p + 1) * dofs);
      ++both;
      const glm::dvec3 target(hand[3 * p], hand[3 * p + 1], hand[3 * p + 2]);
      // joints.npy holds floats: the hand within float rounding of the tolerance.
      worst_hand = std::max(worst_hand, glm::length(effector_position(chain, base, pb) - target));
      // The built-in targets' actor faces +Z: out, on the right arm's side, is -X.
      const double d = dof_joint_position(chain, elbow, base, pa).x -
                       dof_joint_position(chain, elbow, base, pb).x;
      gain += d;
      farther += d > 0.0;
    }
  }
  INFO("frames converged in both " << both << ", elbow farther out on " << farther << ", by "
                                   << gain / double(both) << " m on average, hand error "
                                   << worst_hand);
  REQUIRE(both > 1000);
  CHECK(worst_hand <= 2e-5);
  CHECK(double(farther) >= 0.9 * double(both));
  CHECK(gain / double(both) >= 0.02);
}

TEST_CASE("retarget and sequence refuse bad --elbow values with exit 2, writing nothing",
          "[cpu][cli][ik]") {
  TempDir dir;
  const fs::path out = dir / "out";
  const fs::path objects = write_text(dir / "objects.json", R"({"format": "massreach.sequence/1",
    "objects": [{"position": [-0.2, 1.2, 0.4]}]})");
  struct Bad {
    std::vector<std::string> args;
    std::string message;
  };
  const std::vector<std::string> ik{"retarget", "--ik", "--backend", "cpu", "--out", out.string()};
  const auto with = [](std::vector<std::string> a, const std::vector<std::string>& extra) {
    a.insert(a.end(), extra.begin(), extra.end());
    return a;
  };
  const std::vector<Bad> cases{
      {with(ik, {"--elbow", "sideways"}), "--elbow: sideways: expected down, out or a point"},
      {with(ik, {"--elbow", "1,2"}), "expected down, out or a point X,Y,Z"},
      {with(ik, {"--elbow", "1,2,3,4"}), "expected down, out or a point X,Y,Z"},
      {with(ik, {"--elbow", "nan,0,0"}), "expected down, out or a point X,Y,Z"},
      {with(ik, {"--elbow", "0,,1"}), "expected down, out or a point X,Y,Z"},
      {with(ik, {"--elbow", "down", "--chain", "RightHand:RightHand_end"}), "has no elbow"},
      {with(ik, {"--elbow", "out", "--chain", "RightForeArm:RightHand_end"}),
       "starts at the elbow"},
      {{"retarget", "--elbow", "down", "--backend", "cpu", "--out", out.string()}, "--ik"},
      {with(ik, {"--elbow", "down", "--elbow-weight", "0"}), "--elbow-weight"},
      {with(ik, {"--elbow", "down", "--elbow-weight", "-1"}), "--elbow-weight"},
      {with(ik, {"--elbow-weight", "2"}), "--elbow"},
      {{"sequence", "--objects", objects.string(), "--backend", "cpu", "--elbow", "up", "--out",
        out.string()},
       "--elbow: up: expected down, out or a point"},
  };
  for (const Bad& bad : cases) {
    const CliRun run = run_cli(bad.args);
    INFO(run.output);
    CHECK(run.exit_code == 2);
    CHECK_THAT(run.output, Contains(bad.message));
    CHECK_FALSE(fs::exists(out));
  }
}

TEST_CASE("sequence --elbow out moves the elbow out over the whole sequence", "[cpu][cli][ik]") {
  TempDir dir;
  const Actor actor{{0.0, kDefaultHumanPelvisHeight, 0.0}, {1.0, 0.0, 0.0, 0.0}};
  const fs::path objects = write_text(dir / "objects.json", R"({"format": "massreach.sequence/1",
    "actor": {"position": [0, 0.98, 0]},
    "objects": [{"position": [-0.3, 1.2, 0.4]}, {"position": [-0.1, 1.0, 0.35]},
                {"position": [-0.35, 1.35, 0.3]}]})");
  const auto sequence = [&](const fs::path& out, const std::vector<std::string>& extra) {
    std::vector<std::string> a{"sequence", "--objects", objects.string(), "--backend",
                               "cpu",      "--out",     out.string()};
    a.insert(a.end(), extra.begin(), extra.end());
    const CliRun run = run_cli(a);
    INFO(run.output);
    REQUIRE(run.exit_code == 0);
  };
  sequence(dir / "plain", {});
  sequence(dir / "out", {"--elbow", "out", "--elbow-weight", "4"});
  const ChainModel chain = load_virtual_human(JobSpec{}).chain;
  const glm::dmat4 base = chain_base(chain, actor);
  const std::uint32_t elbow = make_elbow_hint(chain, "out").dof;
  const NpyArray ja = read_npy(dir / "plain" / "joints.npy"),
                 jb = read_npy(dir / "out" / "joints.npy");
  const NpyArray sa = read_npy(dir / "plain" / "ik_status.npy"),
                 sb = read_npy(dir / "out" / "ik_status.npy");
  const std::size_t dofs = chain.dofs.size();
  REQUIRE(ja.shape == jb.shape);
  std::size_t both = 0, farther = 0;
  for (std::size_t f = 0; f < sa.bytes().size(); ++f) {
    if (sa.bytes()[f] != 0 || sb.bytes()[f] != 0) continue;
    ++both;
    std::vector<double> qa(ja.floats().begin() + f * dofs, ja.floats().begin() + (f + 1) * dofs);
    std::vector<double> qb(jb.floats().begin() + f * dofs, jb.floats().begin() + (f + 1) * dofs);
    // The actor faces +Z: out, on the right arm's side, is -X.
    farther +=
        dof_joint_position(chain, elbow, base, qb).x < dof_joint_position(chain, elbow, base, qa).x;
  }
  INFO("frames converged in both " << both << ", elbow farther out on " << farther);
  REQUIRE(both > 300);
  CHECK(double(farther) >= 0.9 * double(both));
  // Each clips.json records how it was solved.
  const nlohmann::json plain = read_json(dir / "plain" / "clips.json")["job"];
  const nlohmann::json hinted = read_json(dir / "out" / "clips.json")["job"];
  CHECK(plain["elbow"].is_null());
  CHECK(plain["ik_settings"]["max_iterations"] == IkSettings{}.max_iterations);
  CHECK(plain["ik_settings"]["tolerance"] == IkSettings{}.tolerance);
  CHECK(hinted["elbow"] == "out");
  CHECK(hinted["ik_settings"]["elbow_weight"] == 4.0);
}

TEST_CASE("retarget --ik --orientation-weight brings the hand to the demos' orientation",
          "[cpu][cli][ik][orientation]") {
  TempDir dir;
  const double weight = 0.3;
  const PoseJob job = reachable_pose_job(weight);
  const fs::path demos = write_text(dir / "demos.json", demos_json(job.demos).dump());
  const fs::path targets = write_text(dir / "targets.json", targets_json(job.targets).dump());
  const fs::path out = dir / "out";
  const CliRun run = run_cli({"retarget", "--demos", demos.string(), "--targets", targets.string(),
                              "--ik", "--orientation-weight", "0.3", "--frame", "object-shoulder",
                              "--bvh", "0", "--backend", "cpu", "--verify", "--out", out.string()});
  INFO(run.output);
  REQUIRE(run.exit_code == 0);
  CHECK_THAT(run.output, Contains("orientation error"));
  CHECK_THAT(run.output, Contains("ik_orientation_error.npy"));

  JobSpec spec;
  spec.ik = true;
  spec.settings.orientation_weight = weight;
  const VirtualHuman human = load_virtual_human(spec);
  // The wrist is in the chain: 7 DOFs through RightHand_end, whose parent is the wrist.
  REQUIRE(human.chain.dofs.size() == 7);
  const IkResult r = read_ik_result(out, human.chain);
  CHECK(r.clips["job"]["files"]["ik_orientation_error"] == "ik_orientation_error.npy");
  const NpyArray turn_error = read_npy(out / "ik_orientation_error.npy");
  const std::uint64_t frames = job.demos.demos[0].hand.size();
  REQUIRE(turn_error.type == NpyType::Float32);
  REQUIRE(turn_error.shape == std::vector<std::uint64_t>{2 * frames});
  const NpyArray clip_max = read_npy(out / "clip_ik_max_orientation_error.npy");
  REQUIRE(clip_max.shape == std::vector<std::uint64_t>{2});

  const std::size_t dofs = human.chain.dofs.size();
  std::uint64_t converged = 0;
  for (std::uint64_t c = 0; c < 2; ++c) {
    const glm::dmat4 base = chain_base(human.chain, *job.targets.targets[c].actor);
    float largest = 0.0f;
    for (std::uint64_t f = 0; f < frames; ++f) {
      const std::uint64_t p = c * frames + f;
      std::vector<double> q(dofs);
      for (std::size_t k = 0; k < dofs; ++k) q[k] = r.joints.floats()[p * dofs + k];
      // The written joints, by FK, against the recorded orientation turned by the frame change.
      const double turn =
          rotation_angle(effector_rotation(human.chain, base, q), job.turns[c] * job.recorded[f]);
      CHECK(turn < 3.14159265358979323846 / 180.0);
      CHECK(std::abs(turn - double(turn_error.floats()[p])) < 1e-4);
      CHECK(r.ik_error.floats()[p] < 1e-4f);
      largest = std::max(largest, turn_error.floats()[p]);
      if (r.ik_status.bytes()[p] == 0) ++converged;
    }
    CHECK(clip_max.floats()[c] == largest);
  }
  CHECK(converged >= 2 * frames * 95 / 100);
  CHECK_THAT(run.output, Contains("verify:   ok"));
  // The finished result made again from clips.json (its orientation settings recorded there)
  // and checked with the orientation rules.
  const CliRun later = run_cli({"verify", out.string()});
  INFO(later.output);
  CHECK(later.exit_code == 0);
  CHECK_THAT(later.output, Contains("orient "));
  CHECK_THAT(later.output, Contains("verify:   ok"));
  CHECK(r.clips["job"]["ik_settings"]["orientation_weight"] == weight);

  // Weight 0: the position-only job, with no orientation output.
  const fs::path plain = dir / "plain";
  const CliRun position_only = run_cli({"retarget", "--demos", demos.string(), "--targets",
                                        targets.string(), "--ik", "--frame", "object-shoulder",
                                        "--bvh", "0", "--backend", "cpu", "--out", plain.string()});
  REQUIRE(position_only.exit_code == 0);
  CHECK_FALSE(fs::exists(plain / "ik_orientation_error.npy"));
  CHECK_FALSE(read_json(plain / "clips.json")["job"]["files"].contains("ik_orientation_error"));
}

TEST_CASE("retarget refuses a bad orientation weight and demos without orientations",
          "[cpu][cli][ik][orientation]") {
  TempDir dir;
  const PoseJob job = reachable_pose_job(0.3);
  DemoSet bare = job.demos;
  bare.demos[0].hand_orientation.clear();
  const fs::path demos = write_text(dir / "demos.json", demos_json(job.demos).dump());
  const fs::path bare_demos = write_text(dir / "bare.json", demos_json(bare).dump());
  const fs::path targets = write_text(dir / "targets.json", targets_json(job.targets).dump());
  const fs::path out = dir / "out";
  const auto args = [&](const fs::path& d, std::vector<std::string> extra) {
    std::vector<std::string> a{"retarget",  "--demos", d.string(), "--targets", targets.string(),
                               "--backend", "cpu",     "--out",    out.string()};
    a.insert(a.end(), extra.begin(), extra.end());
    return a;
  };
  check_refused(args(demos, {"--ik", "--orientation-weight", "-1"}), out, {"--orientation-weight"});
  check_refused(args(demos, {"--orientation-weight", "0.3"}), out,
                {"--orientation-weight", "--ik"});
  check_refused(args(bare_demos, {"--ik", "--orientation-weight", "0.3"}), out,
                {"bare.json", "pose-reach", "hand_orientation"});
}
