// End to end: the massreach binary on small jobs, checked against the CPU reference.
#include <cmath>
#include <filesystem>
#include <random>

#include <catch2/catch.hpp>
#include <glm/gtc/quaternion.hpp>
#include <nlohmann/json.hpp>

#include "massreach/io.hpp"
#include "massreach/plan.hpp"
#include "support.hpp"

using namespace massreach;
using namespace massreach::test;
namespace fs = std::filesystem;

namespace {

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
    write_text(demos_file, demos_json(demos).dump(1));
    write_text(targets_file, targets_json(targets).dump(1));
  }
};

void check_result(const fs::path& out, const SmallJob& job, FrameKind kind) {
  const RetargetPlan plan = make_retarget_plan(
      job.demos, resolve_situations(job.targets, "targets.json", kind), {kind, AxisMode::Up, true});
  const NpyArray hand = read_npy(out / "hand.npy");
  REQUIRE(hand.type == NpyType::Float32);
  REQUIRE(hand.shape == std::vector<std::uint64_t>{plan.point_count(), 3});
  const nlohmann::json clips = nlohmann::json::parse(read_text(out / "clips.json"));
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
  job.write(dir / "demos.json", dir / "targets.json");
  for (FrameKind kind : {FrameKind::ObjectHand, FrameKind::ObjectShoulder}) {
    const auto run =
        run_cli({"retarget", "--demos", (dir / "demos.json").string(), "--targets",
                 (dir / "targets.json").string(), "--frame", to_string(kind), "--backend", "cpu",
                 "--chunk-points", "100", "--verify", "--out", (dir / "out").string()});
    INFO(run.output);
    REQUIRE(run.exit_code == 0);
    CHECK_THAT(run.output, Catch::Contains("verify:") && Catch::Contains("ok"));
    check_result(dir / "out", job, kind);
    CHECK_FALSE(fs::exists(dir / "out.partial"));
  }
}

TEST_CASE("massreach retarget on bad input: clear error, exit 2, no output", "[cpu][cli]") {
  TempDir dir;
  const SmallJob job(1, 10, 2);
  job.write(dir / "demos.json", dir / "targets.json");
  write_text(dir / "broken.json", R"({"format": "massreach.targets/1", "targets": [)");
  const auto run = run_cli({"retarget", "--demos", (dir / "demos.json").string(), "--targets",
                            (dir / "broken.json").string(), "--backend", "cpu", "--out",
                            (dir / "out").string()});
  INFO(run.output);
  CHECK(run.exit_code == 2);
  CHECK_THAT(run.output, Catch::Contains("broken.json"));
  CHECK_FALSE(fs::exists(dir / "out"));
  CHECK_FALSE(fs::exists(dir / "out.partial"));
}

TEST_CASE("resident memory does not grow with the job size", "[cpu][cli][memory]") {
#ifdef MASSREACH_SANITIZED
  // AddressSanitizer keeps freed memory in quarantine (up to 256 MB) and shadows every byte, so
  // peak RSS there measures the sanitizer, not massreach: the plain build's run checks it.
  WARN("skipped in the sanitizer build: ASan's quarantine and shadow memory dominate RSS");
  return;
#endif
  TempDir dir;
  // 10^6 points (1000 frames x 1000 targets) against 1.6 x 10^7 (4000 x 4000), same chunk size.
  std::vector<long> rss;
  for (int n : {1000, 4000}) {
    const SmallJob job(1, n, n);
    job.write(dir / "demos.json", dir / "targets.json");
    const auto run = run_cli({"retarget", "--demos", (dir / "demos.json").string(), "--targets",
                              (dir / "targets.json").string(), "--backend", "cpu", "--chunk-points",
                              "262144", "--out", (dir / "out").string()});
    INFO(run.output);
    REQUIRE(run.exit_code == 0);
    rss.push_back(run.max_rss_kib);
  }
  INFO("peak RSS: " << rss[0] << " KiB for 10^6 points, " << rss[1] << " KiB for 1.6e7 points");
  // Only the inputs grow (4x, a few MB); the output never sits in memory.
  CHECK(rss[1] - rss[0] < 16 * 1024);
}

TEST_CASE("without Vulkan: exit 3 with a clear message, and --backend cpu still runs",
          "[cpu][cli]") {
  TempDir dir;
  // The loader massreach opens at run time, pointed at nothing: what a machine without
  // libvulkan.so.1 looks like to the process.
  ::setenv("MASSREACH_VULKAN_LIBRARY", (dir / "no-such-libvulkan.so").c_str(), 1);
  const CliRun vulkan = run_cli({"retarget", "--out", (dir / "out").string()});
  const CliRun devices = run_cli({"devices"});
  const CliRun cpu = run_cli({"retarget", "--backend", "cpu", "--out", (dir / "cpu").string()});
  ::unsetenv("MASSREACH_VULKAN_LIBRARY");
  INFO(vulkan.output << devices.output << cpu.output);
  CHECK(vulkan.exit_code == 3);
  CHECK_THAT(vulkan.output, Catch::Contains("Vulkan unavailable") &&
                                Catch::Contains("no-such-libvulkan.so") &&
                                Catch::Contains("--backend cpu"));
  CHECK_FALSE(fs::exists(dir / "out"));
  CHECK(devices.exit_code == 3);
  CHECK(cpu.exit_code == 0);
  CHECK(fs::exists(dir / "cpu" / "hand.npy"));
}
