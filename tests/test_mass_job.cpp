// The mass job: generated target sets, shards and their merge, --outputs, progress output, and
// the two-slot contract of the backends that lets run_job write one chunk while computing the next.
#include <algorithm>
#include <cmath>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <catch2/catch.hpp>
#include <glm/gtc/constants.hpp>

#include "massreach/backend.hpp"
#include "massreach/defaults.hpp"
#include "massreach/engine.hpp"
#include "massreach/io.hpp"
#include "massreach/skeleton.hpp"
#include "massreach/vulkan.hpp"
#include "support.hpp"
#include "vk/vulkan_backend.hpp"

using namespace massreach;
using namespace massreach::test;
namespace fs = std::filesystem;
using Catch::Matchers::Contains;

namespace {

// The built-in human's right shoulder (RightArm) in the world for an actor, by FK of the whole
// skeleton at the zero pose, and the arm's length: the segments from there to RightHand_end.
struct Arm {
  glm::dvec3 shoulder_in_root{0.0};
  double length = 0.0;
};

Arm human_arm() {
  const Skeleton human = default_human();
  const std::vector<glm::dmat4> world =
      forward_kinematics(human, std::vector<double>(human.channel_count, 0.0));
  const int shoulder = human.find("RightArm");
  Arm arm;
  arm.shoulder_in_root = glm::dvec3(world[shoulder][3]);
  for (int j = human.find("RightHand_end"); j != shoulder; j = human.joints[j].parent) {
    arm.length += glm::length(human.joints[j].offset);
  }
  return arm;
}

glm::dvec3 world_shoulder(const Arm& arm, const Actor& actor) {
  return actor.root_position + actor.root_orientation * arm.shoulder_in_root;
}

// Every file under `dir` (relative paths) with its bytes.
std::map<std::string, std::string> tree(const fs::path& dir) {
  std::map<std::string, std::string> files;
  for (const auto& entry : fs::recursive_directory_iterator(dir)) {
    if (entry.is_regular_file()) {
      files[fs::relative(entry.path(), dir).string()] = read_text(entry.path());
    }
  }
  return files;
}

std::vector<std::string> names(const std::map<std::string, std::string>& files) {
  std::vector<std::string> out;
  for (const auto& [name, bytes] : files) out.push_back(name);
  return out;
}

// A small IK job as files: two built-in demos cut to 40 and 50 frames, and `targets` targets
// generated around the built-in human by `massreach targets`.
struct ShardJob {
  fs::path demos, targets;
  ShardJob(const fs::path& dir, int target_count) {
    DemoSet set = default_demos();
    set.demos.resize(2);
    for (std::size_t d = 0; d < 2; ++d) {
      set.demos[d].time.resize(40 + 10 * d);
      set.demos[d].hand.resize(40 + 10 * d);
    }
    demos = write_text(dir / "demos.json", demos_json(set).dump());
    targets = dir / "targets.json";
    const CliRun run = run_cli({"targets", "--samples", std::to_string(target_count), "--seed", "3",
                                "--out", targets.string()});
    INFO(run.output);
    REQUIRE(run.exit_code == 0);
  }
  std::vector<std::string> retarget(const fs::path& out, const std::string& bvh = "5") const {
    return {"retarget", "--demos", demos.string(), "--targets", targets.string(), "--ik",
            "--bvh",    bvh,       "--backend",    "cpu",       "--chunk-points", "200",
            "--quiet",  "--out",   out.string()};
  }
};

// "I/N", built with += (GCC 12's -Werror=restrict misfires on "lit" + std::to_string()).
std::string shard_of(int i, int n) {
  std::string text = std::to_string(i);
  text += '/';
  text += std::to_string(n);
  return text;
}

std::vector<std::string> with(std::vector<std::string> args, const std::vector<std::string>& more) {
  args.insert(args.end(), more.begin(), more.end());
  return args;
}

}  // namespace

TEST_CASE("targets: same arguments and seed give the same bytes, within the asked shells",
          "[cpu][cli][targets]") {
  TempDir dir;
  const Arm arm = human_arm();
  REQUIRE(arm.length > 0.5);
  struct Case {
    std::vector<std::string> args;
    std::size_t per_actor;
  };
  const std::vector<Case> cases{
      {{"--samples", "150", "--orientation", "random"}, 150},
      {{"--grid", "3,4,2"}, 24},
  };
  for (const Case& c : cases) {
    const std::vector<std::string> base =
        with({"targets", "--reach", "0.4:0.8", "--sector", "120", "--elevation", "-30:45",
              "--actor-grid", "2,3", "--actor-spacing", "2"},
             c.args);
    INFO(base.back());
    const fs::path a = dir / "a.json", b = dir / "b.json", other = dir / "other.json";
    for (const auto& [path, seed] : {std::pair{a, "7"}, std::pair{b, "7"}, std::pair{other, "8"}}) {
      const CliRun run = run_cli(with(base, {"--seed", seed, "--out", path.string()}));
      INFO(run.output);
      REQUIRE(run.exit_code == 0);
    }
    CHECK(read_text(a) == read_text(b));
    // The grid has no randomness; samples and orientations do.
    CHECK((read_text(a) == read_text(other)) == (c.per_actor == 24));

    const TargetSet set = read_targets(a);
    REQUIRE(set.targets.size() == 6 * c.per_actor);
    std::set<std::pair<double, double>> actors;
    double min_fraction = 1e9, max_fraction = 0, max_azimuth = 0, min_el = 90, max_el = -90;
    for (const Target& t : set.targets) {
      REQUIRE(t.actor);
      actors.insert({t.actor->root_position.x, t.actor->root_position.z});
      CHECK(t.actor->root_position.y == kDefaultHumanPelvisHeight);
      const glm::dvec3 d = t.object.position - world_shoulder(arm, *t.actor);
      const double fraction = glm::length(d) / arm.length;
      min_fraction = std::min(min_fraction, fraction);
      max_fraction = std::max(max_fraction, fraction);
      // The actors face +Z: azimuth from +Z in the horizontal plane, elevation above it.
      max_azimuth = std::max(max_azimuth, std::abs(glm::degrees(std::atan2(d.x, d.z))));
      const double el = glm::degrees(std::asin(d.y / glm::length(d)));
      min_el = std::min(min_el, el);
      max_el = std::max(max_el, el);
    }
    INFO("reach " << min_fraction << ".." << max_fraction << " of " << arm.length << " m, azimuth "
                  << max_azimuth << ", elevation " << min_el << ".." << max_el);
    CHECK(actors.size() == 6);
    CHECK(min_fraction >= 0.4 - 1e-9);
    CHECK(max_fraction <= 0.8 + 1e-9);
    CHECK(max_azimuth <= 60 + 1e-6);
    CHECK(min_el >= -30 - 1e-6);
    CHECK(max_el <= 45 + 1e-6);
    // Samples fill the shell: some near each bound.
    CHECK(max_fraction - min_fraction > 0.25);
    CHECK(max_azimuth > 40);
  }
}

TEST_CASE("targets: bad ranges and actors files are bad input (exit 2), naming the problem",
          "[cpu][cli][targets]") {
  TempDir dir;
  const std::string out = (dir / "t.json").string();
  for (const auto& [args, message] : std::vector<std::pair<std::vector<std::string>, std::string>>{
           {{"--samples", "5", "--reach", "0.9:0.2"}, "reach"},
           {{"--samples", "5", "--sector", "400"}, "sector"},
           {{"--grid", "2,0,2"}, "--grid"},
           {{"--samples", "5", "--grid", "2,2,2"}, "either a grid or a sample count"},
           {{"--samples", "5", "--actors",
             write_text(dir / "a.json",
                        "{\"format\": \"massreach.actors/1\", "
                        "\"actors\": [{\"position\": [0, 1]}]}")
                 .string()},
            "actors[0].position"}}) {
    const CliRun run = run_cli(with(with({"targets"}, args), {"--out", out}));
    INFO(run.output);
    CHECK(run.exit_code == 2);
    CHECK_THAT(run.output, Contains(message));
    CHECK_FALSE(fs::exists(out));
  }
}

TEST_CASE("shards merged are the whole job byte for byte (N = 1, 3, 7; 22 clips)",
          "[cpu][cli][shard]") {
  TempDir dir;
  const ShardJob job(dir.path(), 11);
  const fs::path whole = dir / "whole";
  const CliRun run = run_cli(job.retarget(whole));
  INFO(run.output);
  REQUIRE(run.exit_code == 0);
  const auto expected = tree(whole);
  REQUIRE(expected.count("joints.npy") == 1);
  REQUIRE(expected.count("bvh/clip_4.bvh") == 1);
  REQUIRE(read_result_clips(whole).size() == 22);

  for (int n : {1, 3, 7}) {
    INFO("N = " << n);
    std::vector<std::string> merge{"merge", (dir / "merged").string() + std::to_string(n)};
    for (int i = 0; i < n; ++i) {
      const fs::path shard = (dir / "shard").string() + std::to_string(n) + "_" + std::to_string(i);
      const CliRun s = run_cli(with(job.retarget(shard), {"--shard", shard_of(i, n)}));
      INFO(s.output);
      REQUIRE(s.exit_code == 0);
      // A shard holds its own slice only.
      CHECK(read_result_clips(shard).size() == std::size_t(22 * (i + 1) / n - 22 * i / n));
      merge.push_back(shard.string());
    }
    // Shards given out of order merge the same.
    std::reverse(merge.begin() + 2, merge.end());
    const CliRun m = run_cli(merge);
    INFO(m.output);
    REQUIRE(m.exit_code == 0);
    const auto merged = tree(merge[1]);
    CHECK(names(merged) == names(expected));
    for (const auto& [name, bytes] : expected) {
      INFO(name);
      CHECK((merged.count(name) == 1 && merged.at(name) == bytes));
    }
  }
}

TEST_CASE("merge refuses missing, duplicated and foreign shards, writing nothing",
          "[cpu][cli][shard]") {
  TempDir dir;
  const ShardJob job(dir.path(), 5);
  fs::create_directories(dir / "other");
  const ShardJob other(dir / "other", 6);
  std::vector<std::string> shards;
  for (int i = 0; i < 3; ++i) {
    shards.push_back((dir / "s").string() + std::to_string(i));
    REQUIRE(run_cli(with(job.retarget(shards.back()), {"--shard", shard_of(i, 3)})).exit_code == 0);
  }
  const std::string foreign = (dir / "foreign").string();
  REQUIRE(run_cli(with(other.retarget(foreign), {"--shard", "2/3"})).exit_code == 0);
  const std::string whole = (dir / "whole").string();
  REQUIRE(run_cli(job.retarget(whole)).exit_code == 0);

  const std::string out = (dir / "merged").string();
  for (const auto& [given, message] : std::vector<std::pair<std::vector<std::string>, std::string>>{
           {{shards[0], shards[2]}, "shard 1/3 is missing"},
           {{shards[0], shards[1], shards[1], shards[2]}, "given twice"},
           {{shards[0], shards[1], foreign}, "a shard of a different job"},
           {{shards[0], shards[1], whole}, "without --shard"},
       }) {
    const CliRun m = run_cli(with({"merge", out}, given));
    INFO(m.output);
    CHECK(m.exit_code == 2);
    CHECK_THAT(m.output, Contains(message));
    CHECK_FALSE(fs::exists(out));
  }
  CHECK(run_cli({"retarget", "--shard", "3/3", "--out", out}).exit_code == 2);
}

TEST_CASE("retarget --outputs writes exactly the arrays asked for", "[cpu][cli][outputs]") {
  TempDir dir;
  const ShardJob job(dir.path(), 4);
  const fs::path all = dir / "all";
  REQUIRE(run_cli(job.retarget(all, "0")).exit_code == 0);
  const auto everything = tree(all);
  const std::vector<std::string> columns{"clip_flags.npy", "clip_frame_offset.npy",
                                         "clip_ik_max_error.npy", "clip_ik_status_counts.npy",
                                         "clip_max_joint_step.npy"};
  for (const std::string& list : {std::string("joints"), std::string("ik_status,hand"),
                                  std::string("hand,joints,ik_error,ik_status")}) {
    INFO(list);
    const fs::path out = dir / list;
    const CliRun run = run_cli(with(job.retarget(out, "0"), {"--outputs", list}));
    INFO(run.output);
    REQUIRE(run.exit_code == 0);
    std::set<std::string> expected{"clips.json", ".massreach-result"};
    expected.insert(columns.begin(), columns.end());
    nlohmann::json files = nlohmann::json::object();
    std::set<std::string> asked;
    std::istringstream parts(list);
    for (std::string part; std::getline(parts, part, ',');) asked.insert(part);
    for (const std::string name : {"hand", "joints", "ik_error", "ik_status"}) {
      if (asked.count(name) == 0) continue;
      expected.insert(name + ".npy");
      files[name] = name + ".npy";
    }
    const auto written = tree(out);
    const std::vector<std::string> got = names(written);
    CHECK(std::set<std::string>(got.begin(), got.end()) == expected);
    CHECK(nlohmann::json::parse(written.at("clips.json"))["job"]["files"] == files);
    // What is written is what the full run wrote.
    for (const std::string& name : expected) {
      if (name != "clips.json") CHECK(written.at(name) == everything.at(name));
    }
  }
  for (const std::string bad : {"joints,joints", "hands", ""}) {
    const CliRun run = run_cli(with(job.retarget(dir / "bad"), {"--outputs", bad}));
    INFO(run.output);
    CHECK(run.exit_code == 2);
    CHECK_THAT(run.output, Contains("--outputs"));
  }
  const CliRun no_ik = run_cli({"retarget", "--backend", "cpu", "--outputs", "hand,joints", "--out",
                                (dir / "bad").string()});
  CHECK(no_ik.exit_code == 2);
  CHECK_THAT(no_ik.output, Contains("needs --ik"));
  CHECK_FALSE(fs::exists(dir / "bad"));
}

TEST_CASE("progress: plain lines when not on a terminal, nothing with --quiet",
          "[cpu][cli][progress]") {
  TempDir dir;
  const ShardJob job(dir.path(), 20);  // 40 clips; 200-point chunks hold 4 or 5 clips
  std::vector<std::string> args = job.retarget(dir / "out");
  args.erase(std::find(args.begin(), args.end(), "--quiet"));
  const CliRun loud = run_cli(args);
  INFO(loud.output);
  REQUIRE(loud.exit_code == 0);
  std::vector<std::string> lines;
  std::istringstream in(loud.output);
  for (std::string line; std::getline(in, line);) {
    if (line.starts_with("progress: ")) lines.push_back(line);
  }
  // One line per 10% step passed (at most 10), the last at 100%, no carriage returns (no bar).
  CHECK(lines.size() >= 5);
  CHECK(lines.size() <= 10);
  REQUIRE_FALSE(lines.empty());
  CHECK_THAT(lines.back(), Contains("40/40 clips (100%)"));
  CHECK_THAT(lines.back(), Contains("frames/s"));
  CHECK_THAT(lines.back(), Contains("ETA 0:00"));
  CHECK(loud.output.find('\r') == std::string::npos);
  CHECK_THAT(loud.output, Contains("massreach: 2 demos x 20 targets -> 40 clips"));

  const CliRun quiet = run_cli(job.retarget(dir / "out"));
  INFO(quiet.output);
  REQUIRE(quiet.exit_code == 0);
  CHECK(quiet.output.find("progress") == std::string::npos);
  CHECK_THAT(quiet.output, Contains("massreach: 2 demos x 20 targets -> 40 clips"));
}

namespace {

// A backend's result of one run() stays valid and unchanged through the next run() (the two-slot
// contract run_job's overlap relies on), here with the second chunk larger, so the backend grows
// its buffers in between.
void check_two_slots(Backend& backend) {
  const JobPlan plan = random_reach_plan(40, 30, 11);
  const ClipRange first{0, 3}, second{3, 60};
  const ChunkResult a = backend.run(plan, first);
  const std::vector<float> hand(a.hand.begin(), a.hand.end());
  const std::vector<float> joints(a.joints.begin(), a.joints.end());
  const std::vector<std::uint8_t> status(a.ik_status.begin(), a.ik_status.end());
  const ChunkResult b = backend.run(plan, second);
  REQUIRE(b.hand.size() == 60 * 30 * 3);
  CHECK(std::equal(a.hand.begin(), a.hand.end(), hand.begin(), hand.end()));
  CHECK(std::equal(a.joints.begin(), a.joints.end(), joints.begin(), joints.end()));
  CHECK(std::equal(a.ik_status.begin(), a.ik_status.end(), status.begin(), status.end()));
  // And the slots alternate: a third call reuses the first slot, leaving the second's intact.
  const std::vector<float> hand_b(b.hand.begin(), b.hand.end());
  const ChunkResult c = backend.run(plan, first);
  CHECK(std::equal(b.hand.begin(), b.hand.end(), hand_b.begin(), hand_b.end()));
  CHECK(std::equal(c.hand.begin(), c.hand.end(), hand.begin(), hand.end()));
}

}  // namespace

TEST_CASE("CPU backend: a chunk's views survive the next run()", "[cpu][slots]") {
  const auto backend = make_cpu_backend(2);
  check_two_slots(*backend);
}

TEST_CASE("Vulkan backend: a chunk's views survive the next run(), buffers grown or not",
          "[gpu][slots]") {
  const std::uint64_t validation_start = vulkan_validation_messages();
  const auto backend = make_vulkan_backend(VulkanOptions{});
  check_two_slots(*backend);
  CHECK(vulkan_validation_messages() == validation_start);
}

namespace {

// A run that does not want the hand leaves it out and computes the IK arrays it would have
// computed with it, byte for byte, here on a job whose repairs splice clips.
void check_run_without_hand(Backend& backend) {
  const JobPlan plan = spread_reach_plan(6, FrameKind::ObjectShoulder, 0.6, 23);
  const ClipRange all{0, plan.retarget.clip_count()};
  const ChunkResult with = backend.run(plan, all);
  REQUIRE(with.hand.size() == plan.retarget.point_count() * 3);
  const std::vector<float> joints(with.joints.begin(), with.joints.end());
  const std::vector<float> errors(with.ik_error.begin(), with.ik_error.end());
  const std::vector<std::uint8_t> statuses(with.ik_status.begin(), with.ik_status.end());
  // The forward pass misses frames here, so the repairs run.
  REQUIRE(std::count_if(statuses.begin(), statuses.end(), [](std::uint8_t s) {
            return s == std::uint8_t(IkStatus::LimitBound) ||
                   s == std::uint8_t(IkStatus::IterationCap);
          }) > 0);
  const ChunkResult without = backend.run(plan, all, {.hand = false});
  CHECK(without.hand.empty());
  CHECK(std::equal(without.joints.begin(), without.joints.end(), joints.begin(), joints.end()));
  CHECK(std::equal(without.ik_error.begin(), without.ik_error.end(), errors.begin(), errors.end()));
  CHECK(std::equal(without.ik_status.begin(), without.ik_status.end(), statuses.begin(),
                   statuses.end()));
}

}  // namespace

TEST_CASE("CPU backend: a run without the hand computes the same IK arrays", "[cpu][outputs]") {
  const auto backend = make_cpu_backend(2);
  check_run_without_hand(*backend);
}

TEST_CASE("Vulkan backend: a run without the hand computes the same IK arrays", "[gpu][outputs]") {
  const std::uint64_t validation_start = vulkan_validation_messages();
  // Host-visible buffers used in place, and device-local ones, whose outputs are copied back for
  // the host: the hand's copy is left out.
  for (const VulkanOptions::Buffers buffers :
       {VulkanOptions::Buffers::HostVisible, VulkanOptions::Buffers::DeviceLocal}) {
    VulkanOptions options;
    options.buffers = buffers;
    VulkanBackend backend(options);
    INFO("device-local buffers: " << backend.device_local_buffers());
    check_run_without_hand(backend);
    CHECK(backend.last_gpu_seconds().has_value());
  }
  CHECK(vulkan_validation_messages() == validation_start);
}

TEST_CASE("uint32 and uint64 arrays round-trip and copy block-wise", "[cpu][io]") {
  TempDir dir;
  std::vector<std::uint64_t> offsets{0, 1ull << 40, 7, 123456789012345ull};
  std::vector<std::uint32_t> counts{1, 2, 3, 4, 5, 6, 0xffffffffu, 8};
  {
    NpyWriter w(dir / "u8.npy", NpyType::UInt64, {offsets.size()});
    w.write(std::span<const std::uint64_t>(offsets));
    w.finish();
    NpyWriter c(dir / "u4.npy", NpyType::UInt32, {2, 4});
    c.write(std::span<const std::uint32_t>(counts));
    c.finish();
  }
  const NpyArray u8 = read_npy(dir / "u8.npy");
  CHECK(read_text(dir / "u8.npy").substr(10).starts_with("{'descr': '<u8',"));
  CHECK(std::equal(u8.uint64s().begin(), u8.uint64s().end(), offsets.begin(), offsets.end()));
  const NpyArray u4 = read_npy(dir / "u4.npy");
  CHECK(u4.shape == std::vector<std::uint64_t>{2, 4});
  CHECK(std::equal(u4.uint32s().begin(), u4.uint32s().end(), counts.begin(), counts.end()));
  // Two copies of u4's data into one [4, 4] array.
  NpyWriter both(dir / "both.npy", NpyType::UInt32, {4, 4});
  copy_npy_data(dir / "u4.npy", both);
  copy_npy_data(dir / "u4.npy", both);
  both.finish();
  const NpyArray both_read = read_npy(dir / "both.npy");  // uint32s() views its data
  const auto all = both_read.uint32s();
  REQUIRE(all.size() == 16);
  CHECK(std::equal(all.begin() + 8, all.end(), counts.begin(), counts.end()));
  NpyWriter wrong(dir / "wrong.npy", NpyType::Float32, {8});
  CHECK_THROWS_WITH(wrong.write(std::span<const std::uint32_t>(counts)),
                    Contains("<u4 data for a <f4 array"));
}
