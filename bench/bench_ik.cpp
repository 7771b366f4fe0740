// IK frame-solves per second on Vulkan and on the CPU reference (1 thread and all), for the
// built-in human's 7-DOF right arm with the full solver (limits, null-space pull, statuses).
// Prints JSON with the devices, the fraction of frames within 1 mm, and the CPU reference's
// iterations per frame.
//
//   bench_ik [--clips N] [--repeats R]
//
// The job: the built-in demonstrations (120 Hz, 121-145 frames) replayed object-hand against N/3
// random objects within the arm's reach; each clip is solved frame by frame, warm-started.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "bench_common.hpp"
#include "massreach/defaults.hpp"

using namespace massreach;

namespace {

// Iterations per frame of the reference solver on the same job (a sample of clips).
double reference_iterations(const JobPlan& plan) {
  IkWorkspace ws;
  ClipReference clip;
  std::uint64_t frames = 0, iterations = 0;
  for (std::uint64_t c = 0; c < std::min<std::uint64_t>(plan.retarget.clip_count(), 300); ++c) {
    reference_clip(plan, c, ws, clip);
    for (std::uint32_t n : clip.ik_iterations) iterations += n;
    frames += clip.ik_iterations.size();
  }
  return double(iterations) / double(frames);
}

}  // namespace

int main(int argc, char** argv) {
  std::uint64_t clips = 12'000;
  int repeats = 3;
  for (int i = 1; i + 1 < argc; i += 2) {
    if (std::strcmp(argv[i], "--clips") == 0) clips = std::strtoull(argv[i + 1], nullptr, 10);
    if (std::strcmp(argv[i], "--repeats") == 0) repeats = std::atoi(argv[i + 1]);
  }
  const JobPlan plan =
      random_reach_plan(std::max<std::uint64_t>(1, clips / default_demos().demos.size()), 0, 11);
  const unsigned threads = resolve_thread_count(0);
  nlohmann::json report = {{"benchmark", "ik frame-solves"},
                           {"chain", "built-in human RightArm:RightHand_end"},
                           {"dofs", plan.ik->chain.dofs.size()},
                           {"clips", plan.retarget.clip_count()},
                           {"frames", plan.retarget.point_count()},
                           {"max_iterations", plan.ik->settings.max_iterations},
                           {"tolerance_m", plan.ik->settings.tolerance},
                           {"reference_iterations_per_frame", reference_iterations(plan)},
                           {"threads", threads},
                           {"repeats", repeats}};
  const std::vector<bench::NamedBackend> backends = bench::benchmark_backends(report);
  double cpu_one = 0.0;
  for (const bench::NamedBackend& e : backends) {
    std::uint64_t within = 0;
    const bench::Timing t = bench::time_job(*e.backend, plan, repeats, [&](const ChunkResult& r) {
      within += static_cast<std::uint64_t>(
          std::count_if(r.ik_error.begin(), r.ik_error.end(), [](float x) { return x <= 1e-3f; }));
    });
    const double rate = double(plan.retarget.point_count()) / t.wall;
    if (e.name == "cpu-1-thread") cpu_one = rate;
    report["results"][e.name] = {
        {"device", e.backend->device_name()},
        {"wall_seconds", t.wall},
        {"frame_solves_per_s", rate},
        {"fraction_within_1mm", double(within) / double(plan.retarget.point_count())}};
    if (t.gpu > 0.0) {
      report["results"][e.name]["gpu_seconds"] = t.gpu;
      report["results"][e.name]["gpu_frame_solves_per_s"] =
          double(plan.retarget.point_count()) / t.gpu;
    }
  }
  for (const bench::NamedBackend& e : backends) {
    report["results"][e.name]["ratio_to_cpu_1_thread"] =
        report["results"][e.name]["frame_solves_per_s"].get<double>() / cpu_one;
  }
  std::printf("%s\n", report.dump(2).c_str());
  return 0;
}
