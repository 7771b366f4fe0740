// Sequences of reaches: junction gaps under both frames, joint continuity at object-hand
// junctions, the blend, the demo choice, the objects file, and the sequence BVH as assimp reads it.
#include <algorithm>
#include <array>
#include <cmath>
#include <filesystem>
#include <regex>
#include <span>
#include <string>
#include <vector>

#include <catch2/catch.hpp>
#include <glm/geometric.hpp>
#include <nlohmann/json.hpp>

#include "massreach/body_pose.hpp"
#include "massreach/defaults.hpp"
#include "massreach/error.hpp"
#include "massreach/experiment.hpp"
#include "massreach/io.hpp"
#include "massreach/sequence.hpp"
#include "massreach/skeleton.hpp"
#include "massreach/vulkan.hpp"
#include "support.hpp"

using namespace massreach;
using namespace massreach::test;
using Catch::Matchers::Contains;
namespace fs = std::filesystem;

namespace {

// The paper's experiment as set up: the demonstration (a reach from the take), the virtual human,
// and its objects.
const Figure2Setup& experiment() {
  static const Figure2Setup setup = figure2_setup();
  return setup;
}

// Five reaches with the objects placed as in the experiment: its four, then the demonstration's.
SequenceSpec experiment_sequence() {
  SequenceSpec spec;
  spec.actor = experiment().actor;
  for (const glm::dvec3& object : experiment().objects) spec.reaches.push_back({{object, {}}, {}});
  spec.reaches.push_back({{experiment().placed_object, {}}, {}});
  return spec;
}

SequenceResult play(FrameKind frame, double blend = 0.0) {
  SequenceOptions options;
  options.retarget.frame = frame;
  options.blend_seconds = blend;
  const auto backend = make_cpu_backend(1);
  return play_sequence(experiment().demos, experiment_sequence(), experiment().chain, options,
                       *backend, "test");
}

double max_abs_step(const std::vector<double>& joints, std::size_t dofs, std::uint64_t frame) {
  double largest = 0.0;
  for (std::size_t k = 0; k < dofs; ++k) {
    largest =
        std::max(largest, std::abs(joints[frame * dofs + k] - joints[(frame - 1) * dofs + k]));
  }
  return largest;
}

// The largest per-DOF change between consecutive frames inside reach r, from the arrays.
double within_reach_step(const SequenceResult& s, std::size_t r, std::size_t dofs) {
  double largest = 0.0;
  const SequenceClip& c = s.clips[r];
  for (std::uint64_t f = c.first_frame + 1; f < c.first_frame + c.frame_count; ++f) {
    largest = std::max(largest, max_abs_step(s.joints, dofs, f));
  }
  return largest;
}

}  // namespace

TEST_CASE("object-hand sequences start every reach at the hand; object-shoulder ones jump",
          "[cpu][sequence]") {
  const ChainModel& chain = experiment().chain;
  const std::size_t dofs = chain.dofs.size();
  const SequenceResult oh = play(FrameKind::ObjectHand);
  const SequenceResult os = play(FrameKind::ObjectShoulder);
  REQUIRE(oh.clips.size() == 5);
  REQUIRE(oh.junctions.size() == 4);
  REQUIRE(os.junctions.size() == 4);

  // The first reach starts at the rest posture's hand, by FK here.
  const glm::dvec3 rest_hand =
      effector_position(chain, chain_base(chain, experiment().actor), rest_posture(chain));
  CHECK(glm::length(oh.hand.front() - rest_hand) < 1e-6);

  const SequenceSpec spec = experiment_sequence();
  for (std::size_t j = 0; j < 4; ++j) {
    const SequenceClip& before = oh.clips[j];
    const SequenceClip& after = oh.clips[j + 1];
    const std::uint64_t last = before.first_frame + before.frame_count - 1;
    REQUIRE(after.first_frame == last + 1);
    // Gaps measured on the played path itself, not taken from the junction table.
    const double oh_gap = glm::length(oh.hand[after.first_frame] - oh.hand[last]);
    const double os_gap =
        glm::length(os.hand[os.clips[j + 1].first_frame] -
                    os.hand[os.clips[j].first_frame + os.clips[j].frame_count - 1]);
    CAPTURE(j, oh_gap, os_gap);
    CHECK(oh_gap < 1e-6);
    CHECK(os_gap > 0.01);
    CHECK(oh.junctions[j].gap == Approx(oh_gap).margin(1e-12));
    CHECK(os.junctions[j].gap == Approx(os_gap).margin(1e-12));
    // Every reach ends at its object, so the next one starts there under object-hand.
    CHECK(glm::length(oh.hand[last] - spec.reaches[j].object.position) < 1e-4);

    // IK: the jump across an object-hand junction is no larger than the largest frame step
    // within the two reaches it joins.
    const double jump = max_abs_step(oh.joints, dofs, after.first_frame);
    const double within =
        std::max(within_reach_step(oh, j, dofs), within_reach_step(oh, j + 1, dofs));
    CAPTURE(jump, within);
    CHECK(jump <= within);
    CHECK(oh.junctions[j].max_joint_jump == Approx(jump).margin(1e-12));
    CHECK(oh.junctions[j].max_reach_step == Approx(within).margin(1e-12));
    // Under object-shoulder the arm has to jump to the far start: far more than a frame's step.
    CHECK(os.junctions[j].effector_jump > 0.01);
  }
}

TEST_CASE("sequence --blend moves each next reach's start onto the last reach's end, then lets go",
          "[cpu][sequence]") {
  constexpr double kBlend = 0.25;
  const SequenceResult raw = play(FrameKind::ObjectShoulder);
  const SequenceResult blended = play(FrameKind::ObjectShoulder, kBlend);
  REQUIRE(blended.hand.size() == raw.hand.size());
  const double ft = blended.frame_time;
  for (std::size_t j = 0; j < blended.junctions.size(); ++j) {
    const Junction& junction = blended.junctions[j];
    CAPTURE(j);
    CHECK(junction.gap == Approx(raw.junctions[j].gap).margin(1e-12));
    CHECK(junction.gap > 0.01);
    CHECK(junction.played_gap < 1e-6);
    const SequenceClip& c = blended.clips[j + 1];
    // Past the blend the reach is the replay unchanged; within it the hand moves no faster than
    // the replay plus the minimum-jerk offset's peak speed (1.875 x its mean).
    double raw_step = 0.0;
    for (std::uint64_t f = c.first_frame + 1; f < c.first_frame + c.frame_count; ++f) {
      raw_step = std::max(raw_step, glm::length(raw.hand[f] - raw.hand[f - 1]));
    }
    const double offset_step = 1.875 * junction.gap * ft / kBlend;
    for (std::uint64_t f = c.first_frame; f < c.first_frame + c.frame_count; ++f) {
      const double t = static_cast<double>(f - c.first_frame) * ft;
      if (t >= kBlend) {
        CHECK(glm::length(blended.hand[f] - raw.hand[f]) < 1e-12);
      } else if (f > c.first_frame) {
        CHECK(glm::length(blended.hand[f] - blended.hand[f - 1]) <= raw_step + offset_step + 1e-9);
      }
    }
  }
}

TEST_CASE("the default demo is the one whose recorded object is nearest in the frame's terms",
          "[cpu][sequence]") {
  const DemoSet demos = default_demos();
  const glm::dvec3 shoulder = demos.demos[0].shoulder;
  const glm::dvec3 hand = demos.demos[0].hand.front();
  for (std::size_t d = 0; d < demos.demos.size(); ++d) {
    const glm::dvec3 object = demos.demos[d].object.position;
    CHECK(nearest_demo(demos, FrameKind::ObjectShoulder, shoulder, hand, object) == d);
    CHECK(nearest_demo(demos, FrameKind::ObjectHand, shoulder, hand, object) == d);
  }
  // Object-hand compares hand-to-object vectors: the same object seen from a hand that moved by
  // the offset between two demos' objects picks the other demo.
  const glm::dvec3 moved = hand + (demos.demos[1].object.position - demos.demos[2].object.position);
  CHECK(nearest_demo(demos, FrameKind::ObjectHand, shoulder, moved,
                     demos.demos[1].object.position) == 2);
}

TEST_CASE("the objects file: demo by name or index, errors name the file and the field",
          "[cpu][sequence]") {
  const TempDir dir;
  const DemoSet demos = default_demos();
  const fs::path good = write_text(dir / "good.json", R"({"format": "massreach.sequence/1",
    "actor": {"position": [0.5, 0.98, 0]},
    "objects": [{"position": [0, 1.2, 0.4], "demo": "reach-high"},
                {"position": [0.1, 1.1, 0.4], "orientation": [0, 0, 1, 0], "demo": 2},
                {"position": [0.1, 1.1, 0.4]}]})");
  const SequenceSpec spec = read_sequence(good, demos);
  REQUIRE(spec.reaches.size() == 3);
  CHECK(spec.actor.root_position == glm::dvec3(0.5, 0.98, 0.0));
  CHECK(spec.reaches[0].demo == std::optional<std::size_t>(1));
  CHECK(spec.reaches[1].demo == std::optional<std::size_t>(2));
  CHECK(spec.reaches[1].object.orientation.y == Approx(1.0));
  CHECK_FALSE(spec.reaches[2].demo.has_value());

  const auto error_of = [&](const std::string& body) {
    const fs::path bad = write_text(dir / "bad.json", body);
    try {
      read_sequence(bad, demos);
    } catch (const InputError& e) {
      CHECK(e.file() == bad.string());
      return e.place() + ": " +
             std::string(e.what()).substr(e.file().size() + e.place().size() + 4);
    }
    FAIL("no InputError for " << body);
    return std::string();
  };
  CHECK_THAT(error_of(R"({"format": "massreach.sequence/1", "objects": [{"position": [0, 1, 0],
                          "demo": "reach-low"}]})"),
             Contains("objects[0].demo: no demo named \"reach-low\"") && Contains("reach-high"));
  CHECK_THAT(error_of(R"({"format": "massreach.sequence/1", "objects": [{"position": [0, 1, 0],
                          "demo": 3}]})"),
             Contains("objects[0].demo: expected a demo name or an index below 3"));
  CHECK_THAT(error_of(R"({"format": "massreach.sequence/1", "objects": []})"),
             Contains("objects: expected at least one object"));
  CHECK_THAT(error_of(R"({"format": "massreach.sequence/1", "objects": [{"pos": [0, 1, 0]}]})"),
             Contains("objects[0].pos: unknown field"));
  CHECK_THAT(error_of(R"({"format": "massreach.targets/1", "objects": []})"),
             Contains("format: expected \"massreach.sequence/1\""));
}

TEST_CASE("demos at different frame rates cannot share one sequence", "[cpu][sequence]") {
  DemoSet demos = default_demos();
  for (double& t : demos.demos[1].time) t *= 2.0;
  SequenceSpec spec;
  spec.actor = experiment().actor;
  spec.reaches = {{demos.demos[0].object, 0}, {demos.demos[1].object, 1}};
  const auto backend = make_cpu_backend(1);
  CHECK_THROWS_WITH(
      play_sequence(demos, spec, experiment().chain, SequenceOptions{}, *backend, "o.json"),
      Contains("o.json: objects[1]: demo \"reach-high\" runs at"));
}

TEST_CASE("sequences decoded on Vulkan match the CPU reference, reach by reach",
          "[gpu][sequence]") {
  // One backend, a new plan per reach (each built where the last one was): every reach must be
  // decoded from its own plan, not from the one uploaded before.
  const ChainModel& chain = experiment().chain;
  const auto vulkan = make_vulkan_backend();
  const auto cpu = make_cpu_backend(1);
  for (const FrameKind frame : {FrameKind::ObjectHand, FrameKind::ObjectShoulder}) {
    SequenceOptions options;
    options.retarget.frame = frame;
    const SequenceResult gpu =
        play_sequence(experiment().demos, experiment_sequence(), chain, options, *vulkan, "test");
    const SequenceResult ref =
        play_sequence(experiment().demos, experiment_sequence(), chain, options, *cpu, "test");
    REQUIRE(gpu.hand.size() == ref.hand.size());
    double largest = 0.0;
    for (std::size_t f = 0; f < gpu.hand.size(); ++f) {
      largest = std::max(largest, glm::length(gpu.hand[f] - ref.hand[f]));
    }
    CAPTURE(to_string(frame));
    CHECK(largest < 1e-5);  // float decode against double, positions of about 1 m
    for (const Junction& j : gpu.junctions) {
      if (frame == FrameKind::ObjectHand) CHECK(j.gap < 1e-6);
      if (frame == FrameKind::ObjectShoulder) CHECK(j.gap > 0.01);
    }
  }
}

TEST_CASE("massreach sequence on Vulkan writes one continuous BVH that assimp reads",
          "[gpu][sequence]") {
  const TempDir dir;
  nlohmann::json objects = nlohmann::json::array();
  for (const SequenceReach& r : experiment_sequence().reaches) {
    objects.push_back({{"position", json_vec3(r.object.position)}});
  }
  const fs::path file = write_text(
      dir / "objects.json",
      nlohmann::json{{"format", "massreach.sequence/1"},
                     {"actor", {{"position", json_vec3(experiment().actor.root_position)}}},
                     {"objects", objects}}
          .dump());
  // The experiment's demonstration, a reach from the take, as a demos file.
  const fs::path demos = write_text(dir / "demos.json", demos_json(experiment().demos).dump());
  const fs::path out = dir / "seq";
  const CliRun run = run_cli({"sequence", "--demos", demos.string(), "--objects", file.string(),
                              "--frame", "object-hand", "--out", out.string()});
  INFO(run.output);
  REQUIRE(run.exit_code == 0);
  CHECK_THAT(run.output, Contains("decode on vulkan"));

  std::smatch m;
  REQUIRE(std::regex_search(run.output, m, std::regex("sequence\\.bvh: (\\d+) frames")));
  const long frames = std::stol(m[1]);
  const nlohmann::json clips = nlohmann::json::parse(read_text(out / "clips.json"));
  REQUIRE(clips["clips"].size() == 5);
  REQUIRE(clips["junctions"].size() == 4);
  long sum = 0;
  for (const auto& c : clips["clips"]) {
    CHECK(c["frame_offset"] == sum);
    sum += c["frame_count"].get<long>();
  }
  CHECK(sum == frames);
  CHECK(read_npy(out / "hand.npy").shape == std::vector<std::uint64_t>{std::uint64_t(frames), 3});
  // Decoded in float on the GPU: the gaps are float rounding.
  for (const auto& j : clips["junctions"]) CHECK(j["gap"].get<double>() < 1e-6);

  const BvhFile bvh = read_bvh(out / "sequence.bvh");
  const Skeleton human = default_human();
  REQUIRE(bvh.skeleton.joints.size() == human.joints.size());
  CHECK(bvh.motion.frame_count == std::uint64_t(frames));
  const AssimpView view = assimp_view(out / "sequence.bvh");
  CHECK(view.animations == 1);
  CHECK(view.keys == frames);
  const std::vector<double>& time = experiment().demos.demos[0].time;
  CHECK(view.ticks_per_second == Approx(1.0 / (time[1] - time[0])));
  // Continuous frames: the written animation's hand moves across a junction no more than it does
  // between two frames within a reach (FK of the file's own channels).
  std::vector<glm::dvec3> written_hand;
  const int hand_joint = bvh.skeleton.find("RightHand_end");
  REQUIRE(hand_joint >= 0);
  for (std::uint64_t f = 0; f < bvh.motion.frame_count; ++f) {
    const std::vector<double> values = motion_frame(bvh.skeleton, bvh.motion, "sequence.bvh", f);
    written_hand.push_back(glm::dvec3(forward_kinematics(bvh.skeleton, values)[hand_joint][3]));
  }
  double within = 0.0, across = 0.0;
  for (const auto& c : clips["clips"]) {
    const std::uint64_t first = c["frame_offset"];
    const std::uint64_t count = c["frame_count"];
    if (first > 0) {
      across = std::max(across, glm::length(written_hand[first] - written_hand[first - 1]));
    }
    for (std::uint64_t f = first + 1; f < first + count; ++f) {
      within = std::max(within, glm::length(written_hand[f] - written_hand[f - 1]));
    }
  }
  CAPTURE(within, across);
  CHECK(within > 0.0);
  CHECK(across <= within);
  // One skeleton: a node per joint, one animation channel per joint with BVH channels.
  long animated = 0;
  for (const Joint& j : human.joints) animated += j.channels.empty() ? 0 : 1;
  CHECK(view.nodes == static_cast<long>(human.joints.size()));
  CHECK(view.animation_channels == animated);

  // Blender's own importer (the shared script of test_blender_import.cpp): the frame count, and
  // the hand where hand.npy says on every converged frame.
  if (!have_command("blender")) {
    WARN("blender (Debian's blender package) is not installed: sequence.bvh not imported");
    return;
  }
  const fs::path track_file = dir / "blender.json";
  const ShellResult blender =
      run_shell("blender -b --factory-startup -noaudio --python-exit-code 1 --python " +
                shell_quote(std::string(MASSREACH_SOURCE_DIR) + "/scripts/blender_effector.py") +
                " -- " + shell_quote(track_file.string()) + " " +
                shell_quote((out / "sequence.bvh").string()) + " RightHand_end");
  INFO(blender.output);
  REQUIRE(blender.status == 0);
  const nlohmann::json track =
      nlohmann::json::parse(read_text(track_file))["files"][0]["positions"];
  REQUIRE(track.size() == std::size_t(frames));
  const NpyArray hand = read_npy(out / "hand.npy");
  const NpyArray status = read_npy(out / "ik_status.npy");
  double largest = 0.0;
  for (long f = 0; f < frames; ++f) {
    if (status.bytes()[f] != 0) continue;
    const glm::dvec3 blender_hand(track[f][0].get<double>(), track[f][1].get<double>(),
                                  track[f][2].get<double>());
    const float* p = hand.floats().data() + 3 * f;
    largest = std::max(largest, glm::length(blender_hand - glm::dvec3(p[0], p[1], p[2])));
  }
  CHECK(largest < 1e-4);
}

TEST_CASE("massreach sequence refuses bad input with exit 2 and no output", "[cpu][sequence]") {
  const TempDir dir;
  const fs::path file = write_text(dir / "objects.json",
                                   R"({"format": "massreach.sequence/1", "objects": [
                                       {"position": [0, 1.2, 0.4], "demo": "nope"}]})");
  const fs::path out = dir / "seq";
  const CliRun run =
      run_cli({"sequence", "--objects", file.string(), "--backend", "cpu", "--out", out.string()});
  CHECK(run.exit_code == 2);
  CHECK_THAT(run.output, Contains(file.string() + ": objects[0].demo: no demo named \"nope\""));
  CHECK_FALSE(fs::exists(out));
  const CliRun blend = run_cli({"sequence", "--objects", file.string(), "--blend", "-1",
                                "--backend", "cpu", "--out", out.string()});
  CHECK(blend.exit_code == 2);
  CHECK_THAT(blend.output, Contains("--blend"));
  CHECK_FALSE(fs::exists(out));
}

TEST_CASE("verify, compare and merge refuse a sequence result, saying what it is (exit 2)",
          "[cpu][sequence][verify]") {
  const TempDir dir;
  const fs::path file = write_text(
      dir / "objects.json",
      R"({"format": "massreach.sequence/1", "objects": [{"position": [-0.42, 1.02, 0.36]}]})");
  const fs::path out = dir / "seq";
  const CliRun run =
      run_cli({"sequence", "--objects", file.string(), "--backend", "cpu", "--out", out.string()});
  INFO(run.output);
  REQUIRE(run.exit_code == 0);
  const std::string said = (out / "clips.json").string() +
                           ": format: \"massreach.clips/1\" is a `massreach sequence` result";
  const CliRun verify = run_cli({"verify", out.string()});
  CHECK(verify.exit_code == 2);
  CHECK_THAT(verify.output, Contains(said));
  const CliRun compare = run_cli({"compare", out.string(), out.string()});
  CHECK(compare.exit_code == 2);
  CHECK_THAT(compare.output, Contains(said));
  const CliRun merge = run_cli({"merge", (dir / "merged").string(), out.string()});
  CHECK(merge.exit_code == 2);
  CHECK_THAT(merge.output, Contains(said));
  CHECK_FALSE(fs::exists(dir / "merged"));
}

TEST_CASE("sequence --body-frame N poses the body as frame N of --skeleton", "[cpu][sequence]") {
  // Two objects in front of the shoulder where frame 200 of the CMU take puts it.
  constexpr std::uint64_t kFrame = 200;
  const fs::path take_file = kBvhDir / "01_01.bvh";
  const BvhFile take = read_bvh(take_file);
  Skeleton cmu = take.skeleton;
  scale_skeleton(cmu, 0.056444);
  const std::vector<double> asked = motion_frame(cmu, take.motion, "01_01.bvh", kFrame);
  ChainModel chain = make_chain(cmu, "test", "RightArm", "RightHand");
  follow_body_pose(chain, cmu, asked);
  const Actor actor{{0.0, 0.95, 0.0}, {1.0, 0.0, 0.0, 0.0}};
  const glm::dvec3 shoulder(chain_base(chain, actor) * glm::dvec4(chain.dofs[0].offset, 1.0));
  nlohmann::json objects = nlohmann::json::array();
  for (const glm::dvec3& at : {glm::dvec3(-0.3, -0.3, 0.7), glm::dvec3(0.1, 0.0, 0.8)}) {
    objects.push_back({{"position", json_vec3(shoulder + at * chain_reach(chain))}});
  }
  const TempDir dir;
  const fs::path file =
      write_text(dir / "objects.json",
                 nlohmann::json{{"format", "massreach.sequence/1"},
                                {"actor", {{"position", json_vec3(actor.root_position)}}},
                                {"objects", objects}}
                     .dump());
  const fs::path out = dir / "seq";
  const CliRun run = run_cli({"sequence", "--objects", file.string(), "--skeleton",
                              take_file.string(), "--skeleton-units", "0.056444", "--body-frame",
                              std::to_string(kFrame), "--backend", "cpu", "--out", out.string()});
  INFO(run.output);
  REQUIRE(run.exit_code == 0);

  // Every channel outside the root (the actor) and the chain's DOFs (the IK) holds frame 200's
  // value in every written frame; frame 200 is not the natural pose, so this tells them apart.
  const BvhFile written = read_bvh(out / "sequence.bvh");
  REQUIRE(written.skeleton.channel_count == cmu.channel_count);
  const nlohmann::json clips = nlohmann::json::parse(read_text(out / "clips.json"));
  std::vector<bool> free(cmu.channel_count, true);
  for (const Joint& joint : cmu.joints) {
    for (std::size_t c = 0; c < joint.channels.size(); ++c) {
      const std::string name = joint.name + "." + to_string(joint.channels[c]);
      for (const auto& dof : clips["job"]["dofs"]) {
        if (dof.get<std::string>() == name) free[joint.first_channel + c] = false;
      }
      if (joint.parent < 0) free[joint.first_channel + c] = false;
    }
  }
  const std::vector<double> natural = natural_body_pose(cmu);
  double differs_from_natural = 0.0, worst = 0.0;
  std::size_t compared = 0;
  for (std::uint32_t c = 0; c < cmu.channel_count; ++c) {
    if (!free[c]) continue;
    differs_from_natural = std::max(differs_from_natural, std::abs(asked[c] - natural[c]));
    for (std::uint64_t f = 0; f < written.motion.frame_count; ++f) {
      worst =
          std::max(worst, std::abs(written.motion.values[f * cmu.channel_count + c] - asked[c]));
      ++compared;
    }
  }
  CHECK(compared > 100);
  CHECK(differs_from_natural > 5.0);  // degrees
  CHECK(worst < 1e-4);                // degrees: BVH text precision

  // The arm was solved in that pose: the written effector lands on hand.npy on converged frames.
  const NpyArray hand = read_npy(out / "hand.npy"), status = read_npy(out / "ik_status.npy");
  const int effector = written.skeleton.find("RightHand");
  REQUIRE(effector >= 0);
  double miss = 0.0;
  std::size_t converged = 0;
  for (std::uint64_t f = 0; f < written.motion.frame_count; ++f) {
    if (status.bytes()[f] != 0) continue;
    ++converged;
    const glm::dvec3 fk(forward_kinematics(
        written.skeleton, motion_frame(written.skeleton, written.motion, "seq", f))[effector][3]);
    const float* p = hand.floats().data() + 3 * f;
    miss = std::max(miss, glm::length(fk - glm::dvec3(p[0], p[1], p[2])));
  }
  CHECK(converged > 0);
  CHECK(miss < 1e-4);
}

TEST_CASE("sequence repairs, on by default, converge more frames and keep the velocity bound",
          "[cpu][sequence]") {
  // Ten objects within 0.6 m of the built-in human's right shoulder, some out of reach: with
  // repairs (the default, --ik-repairs 8) frames that --ik-repairs 0 leaves limit-bound converge,
  // and every frame, the junctions between reaches included, stays within the velocity bound.
  const TempDir dir;
  const nlohmann::json objects = nlohmann::json::parse(
      R"([{"position": [-0.49, 1.4, -0.06]}, {"position": [-0.15, 1.94, -0.14]},
          {"position": [-0.53, 1.34, -0.01]}, {"position": [-0.52, 1.09, -0.34]},
          {"position": [0.21, 1.48, 0.17]}, {"position": [-0.65, 1.21, 0.27]},
          {"position": [0.05, 1.93, -0.09]}, {"position": [0.2, 1.61, -0.24]},
          {"position": [-0.19, 1.52, -0.56]}, {"position": [-0.51, 1.77, -0.1]}])");
  const fs::path file =
      write_text(dir / "objects.json",
                 nlohmann::json{{"format", "massreach.sequence/1"}, {"objects", objects}}.dump());
  ChainModel chain = make_chain(default_human(), "(built-in)", "RightArm", "RightHand_end");
  apply_default_limits(chain, default_human());
  const std::size_t dofs = chain.dofs.size();
  std::array<std::int64_t, 2> converged{};
  for (const int repairs : {0, 8}) {
    INFO("repairs " << repairs);
    const fs::path out = dir / ("seq" + std::to_string(repairs));
    std::vector<std::string> args{"sequence", "--objects",   file.string(),
                                  "--frame",  "object-hand", "--backend",
                                  "cpu",      "--out",       out.string()};
    if (repairs == 0) args.insert(args.end(), {"--ik-repairs", "0"});
    const CliRun run = run_cli(args);
    INFO(run.output);
    REQUIRE(run.exit_code == 0);
    const nlohmann::json clips = nlohmann::json::parse(read_text(out / "clips.json"));
    CHECK(clips["job"]["ik_settings"]["repairs"] == repairs);
    const double frame_time = clips["clips"][0]["frame_time"];
    const NpyArray status = read_npy(out / "ik_status.npy");
    converged[repairs > 0] = std::count(status.bytes().begin(), status.bytes().end(), 0);
    const NpyArray joints = read_npy(out / "joints.npy");
    REQUIRE(joints.shape == std::vector<std::uint64_t>{status.shape[0], dofs});
    std::size_t broken = 0;
    const std::span<const float> q = joints.floats();
    for (std::size_t f = 1; f < status.shape[0]; ++f) {
      for (std::size_t k = 0; k < dofs; ++k) {
        const double step = std::abs(double(q[f * dofs + k]) - double(q[(f - 1) * dofs + k]));
        broken += step > chain.dofs[k].max_velocity * frame_time + 1e-5;  // float rounding
      }
    }
    CHECK(broken == 0);
  }
  CHECK(converged[1] > converged[0]);
}
