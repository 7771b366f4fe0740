// End to end: the massreach binary on small jobs, checked against the CPU reference.
#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>

#include <catch2/catch.hpp>
#include <glm/gtc/quaternion.hpp>
#include <nlohmann/json.hpp>

#include "cli_runner.hpp"
#include "massreach/io.hpp"
#include "massreach/plan.hpp"

using namespace massreach;
using massreach::test::run_cli;
using massreach::test::TempDir;
namespace fs = std::filesystem;

namespace {

nlohmann::json vec(const glm::dvec3& v) {
  return {v.x, v.y, v.z};
}

// A small job written as the files a user would give: demos of different lengths, targets with
// shoulder and hand given.
struct SmallJob {
  DemoSet demos;
  TargetSet targets;

  SmallJob(int demo_count, int frames, int target_count) {
    std::mt19937_64 rng(7);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    const auto point = [&](double s) { return glm::dvec3(u(rng), u(rng), u(rng)) * s; };
    for (int d = 0; d < demo_count; ++d) {
      Demo demo;
      demo.name = "reach-" + std::to_string(d);
      demo.shoulder = point(0.3) + glm::dvec3(0, 1.4, 0);
      demo.object.position = point(0.4) + glm::dvec3(0, 1.0, 0.5);
      const glm::dvec3 start = demo.shoulder + glm::dvec3(0, -0.5, 0.1);
      const int n = frames + d;
      for (int i = 0; i < n; ++i) {
        const double s = i / double(n - 1);
        demo.time.push_back(i / 120.0);
        demo.hand.push_back(start + (demo.object.position - start) * s +
                            glm::dvec3(0, 0.1 * std::sin(3.14 * s), 0));
      }
      demos.demos.push_back(demo);
    }
    for (int t = 0; t < target_count; ++t) {
      Target target;
      target.object.position = point(0.5) + glm::dvec3(0, 1.0, 0.5);
      target.object.orientation = glm::angleAxis(u(rng), glm::dvec3(0, 1, 0));
      target.shoulder = point(0.2) + glm::dvec3(0, 1.4, 0);
      target.hand = *target.shoulder + glm::dvec3(0.05, -0.5, 0.1);
      targets.targets.push_back(target);
    }
  }

  void write(const fs::path& demos_file, const fs::path& targets_file) const {
    nlohmann::json d = {{"format", "massreach.demos/1"}, {"up", {0, 1, 0}}};
    for (const Demo& demo : demos.demos) {
      nlohmann::json hand = nlohmann::json::array();
      for (const auto& p : demo.hand) hand.push_back(vec(p));
      d["demos"].push_back(
          {{"name", demo.name},
           {"time", demo.time},
           {"hand", hand},
           {"shoulder", vec(demo.shoulder)},
           {"object", {{"position", vec(demo.object.position)}, {"orientation", {1, 0, 0, 0}}}}});
    }
    nlohmann::json t = {{"format", "massreach.targets/1"}};
    for (const Target& target : targets.targets) {
      const glm::dquat& q = target.object.orientation;
      t["targets"].push_back(
          {{"object",
            {{"position", vec(target.object.position)}, {"orientation", {q.w, q.x, q.y, q.z}}}},
           {"shoulder", vec(*target.shoulder)},
           {"hand", vec(*target.hand)}});
    }
    std::ofstream(demos_file) << d.dump(1);
    std::ofstream(targets_file) << t.dump(1);
  }
};

void check_result(const fs::path& out, const SmallJob& job, FrameKind kind) {
  const RetargetPlan plan = make_retarget_plan(
      job.demos, resolve_situations(job.targets, "targets.json", kind), {kind, AxisMode::Up, true});
  const NpyArray hand = read_npy(out / "hand.npy");
  REQUIRE(hand.type == NpyType::Float32);
  REQUIRE(hand.shape == std::vector<std::uint64_t>{plan.point_count(), 3});
  nlohmann::json clips;
  std::ifstream(out / "clips.json") >> clips;
  REQUIRE(clips["clips"].size() == plan.clip_count());
  double max_diff = 0.0;
  for (std::uint64_t c = 0; c < plan.clip_count(); ++c) {
    const nlohmann::json& entry = clips["clips"][c];
    REQUIRE(entry["index"] == c);
    REQUIRE(entry["demo"] == plan.demo_of(c));
    REQUIRE(entry["target"] == plan.target_of(c));
    REQUIRE(entry["frame_offset"] == plan.clip_first_point(c));
    REQUIRE(entry["frame_count"] == plan.clip_frames(c));
    const Frame& frame = plan.target_frames[plan.target_of(c)];
    for (std::uint32_t f = 0; f < plan.clip_frames(c); ++f) {
      const glm::dvec3 p =
          decode(frame, plan.local_points[plan.demo_first_point[plan.demo_of(c)] + f]);
      for (int k = 0; k < 3; ++k) {
        const double v = hand.floats()[(plan.clip_first_point(c) + f) * 3 + k];
        max_diff = std::max(max_diff, std::abs(v - p[k]));
      }
    }
  }
  CHECK(max_diff < 1e-5);
}

}  // namespace

TEST_CASE("massreach retarget --backend cpu writes the reference result", "[cpu][cli]") {
  TempDir dir;
  const SmallJob job(3, 40, 11);
  job.write(dir.path / "demos.json", dir.path / "targets.json");
  for (FrameKind kind : {FrameKind::ObjectHand, FrameKind::ObjectShoulder}) {
    const auto run =
        run_cli({"retarget", "--demos", (dir.path / "demos.json").string(), "--targets",
                 (dir.path / "targets.json").string(), "--frame", to_string(kind), "--backend",
                 "cpu", "--chunk-points", "100", "--verify", "--out", (dir.path / "out").string()},
                dir.path / "log.txt");
    INFO(run.output);
    REQUIRE(run.exit_code == 0);
    CHECK_THAT(run.output, Catch::Contains("verify:") && Catch::Contains("ok"));
    check_result(dir.path / "out", job, kind);
    CHECK_FALSE(fs::exists(dir.path / "out.partial"));
  }
}

TEST_CASE("massreach retarget on bad input: clear error, exit 2, no output", "[cpu][cli]") {
  TempDir dir;
  const SmallJob job(1, 10, 2);
  job.write(dir.path / "demos.json", dir.path / "targets.json");
  std::ofstream(dir.path / "broken.json") << R"({"format": "massreach.targets/1", "targets": [)";
  const auto run = run_cli({"retarget", "--demos", (dir.path / "demos.json").string(), "--targets",
                            (dir.path / "broken.json").string(), "--backend", "cpu", "--out",
                            (dir.path / "out").string()},
                           dir.path / "log.txt");
  INFO(run.output);
  CHECK(run.exit_code == 2);
  CHECK_THAT(run.output, Catch::Contains("broken.json"));
  CHECK_FALSE(fs::exists(dir.path / "out"));
  CHECK_FALSE(fs::exists(dir.path / "out.partial"));
}

TEST_CASE("resident memory does not grow with the job size", "[cpu][cli][memory]") {
  TempDir dir;
  // 10^6 points (1000 frames x 1000 targets) against 1.6 x 10^7 (4000 x 4000), same chunk size.
  std::vector<long> rss;
  for (int n : {1000, 4000}) {
    const SmallJob job(1, n, n);
    job.write(dir.path / "demos.json", dir.path / "targets.json");
    const auto run = run_cli({"retarget", "--demos", (dir.path / "demos.json").string(),
                              "--targets", (dir.path / "targets.json").string(), "--backend", "cpu",
                              "--chunk-points", "262144", "--out", (dir.path / "out").string()},
                             dir.path / "log.txt");
    INFO(run.output);
    REQUIRE(run.exit_code == 0);
    rss.push_back(run.max_rss_kib);
  }
  INFO("peak RSS: " << rss[0] << " KiB for 10^6 points, " << rss[1] << " KiB for 1.6e7 points");
  // Only the inputs grow (4x, a few MB); the output never sits in memory.
  CHECK(rss[1] - rss[0] < 16 * 1024);
}
