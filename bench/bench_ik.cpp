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

#include "cpu/parallel.hpp"
#include "massreach/backend.hpp"
#include "massreach/defaults.hpp"
#include "massreach/engine.hpp"
#include "massreach/vulkan.hpp"

using namespace massreach;
using Clock = std::chrono::steady_clock;

namespace {

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

struct Timing {
  double seconds = 0.0;
  double within_1mm = 0.0;
};

Timing time_job(Backend& backend, const JobPlan& plan, int repeats) {
  const auto chunks = plan_chunks(plan.retarget, backend.max_chunk_points(plan));
  std::vector<double> seconds;
  Timing timing;
  for (int r = 0; r < repeats; ++r) {
    std::uint64_t within = 0;
    double busy = 0.0;
    for (const ClipRange& range : chunks) {
      const auto start = Clock::now();
      const ChunkResult result = backend.run(plan, range);
      busy += std::chrono::duration<double>(Clock::now() - start).count();
      within += static_cast<std::uint64_t>(std::count_if(
          result.ik_error.begin(), result.ik_error.end(), [](float e) { return e <= 1e-3f; }));
    }
    seconds.push_back(busy);
    timing.within_1mm = double(within) / double(plan.retarget.point_count());
  }
  timing.seconds = median(seconds);
  return timing;
}

// Iterations per frame of the reference solver on the same job (a sample of clips).
double reference_iterations(const JobPlan& plan) {
  IkWorkspace ws;
  const ChainModel& chain = plan.ik->chain;
  std::uint64_t frames = 0, iterations = 0;
  for (std::uint64_t c = 0; c < std::min<std::uint64_t>(plan.retarget.clip_count(), 300); ++c) {
    std::vector<double> q;
    for (const ChainDof& dof : chain.dofs) q.push_back(dof.rest);
    const RetargetPlan& rp = plan.retarget;
    const Frame& frame = rp.target_frames[rp.target_of(c)];
    for (std::uint32_t f = 0; f < rp.clip_frames(c); ++f) {
      const glm::dvec3 target =
          decode(frame, rp.local_points[rp.demo_first_point[rp.demo_of(c)] + f]);
      iterations += solve_frame(chain, plan.ik->settings, plan.ik->target_base[rp.target_of(c)],
                                target, q, ws)
                        .iterations;
      ++frames;
    }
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
  struct Entry {
    std::string name;
    std::unique_ptr<Backend> backend;
  };
  std::vector<Entry> backends;
  try {
    backends.push_back({"vulkan", make_vulkan_backend()});
  } catch (const std::exception& e) {
    report["vulkan_unavailable"] = e.what();
  }
  backends.push_back({"cpu-1-thread", make_cpu_backend(1)});
  backends.push_back({"cpu-all-threads", make_cpu_backend(threads)});
  double cpu_one = 0.0;
  for (const Entry& e : backends) {
    const Timing t = time_job(*e.backend, plan, repeats);
    const double rate = double(plan.retarget.point_count()) / t.seconds;
    if (e.name == "cpu-1-thread") cpu_one = rate;
    report["results"][e.name] = {{"device", e.backend->device_name()},
                                 {"seconds", t.seconds},
                                 {"frame_solves_per_s", rate},
                                 {"fraction_within_1mm", t.within_1mm}};
  }
  for (const Entry& e : backends) {
    report["results"][e.name]["ratio_to_cpu_1_thread"] =
        report["results"][e.name]["frame_solves_per_s"].get<double>() / cpu_one;
  }
  std::printf("%s\n", report.dump(2).c_str());
  return 0;
}
