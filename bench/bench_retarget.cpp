// Decode throughput (points/s) on Vulkan and on the CPU reference (1 thread and all), for 10^4 to
// 10^8 points, beside this machine's memory-copy bandwidth measured in the same run. Prints JSON.
//
//   bench_retarget [--min-points N] [--max-points N] [--repeats R] [--backends a,b,...]
//
// --backends keeps only the named ones (vulkan, cpu-1-thread, cpu-all-threads); the ratio to the
// one-thread CPU reference needs cpu-1-thread among them.
//
// Throughput counts the backend computing every chunk of the job into its output buffers (what
// `massreach retarget` does before writing to disk); file writing is not included. The memory
// bound: decode writes 12 bytes per point and reads almost nothing (each demo's points and each
// target's frame stay in cache), so its ceiling is the rate at which memory absorbs writes;
// `fraction_of_memcpy` compares its output bytes/s with memcpy's copied bytes/s (all threads), and
// `fraction_of_fp32_peak` its GFLOP/s (18 per point) with the machine's peak (bench_common.hpp).
#include <algorithm>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include <glm/gtc/quaternion.hpp>
#include <nlohmann/json.hpp>

#include "bench_common.hpp"

using namespace massreach;

namespace {

// D demos of 125 frames against as many targets as make `points`.
JobPlan make_plan(std::uint64_t points) {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  DemoSet demos;
  for (int d = 0; d < 4; ++d) {
    Demo demo;
    demo.name = "demo-";
    demo.name += std::to_string(d);
    demo.shoulder = {u(rng), 1.4, u(rng)};
    demo.object.position = {u(rng), 1.0, 0.5 + u(rng)};
    for (int i = 0; i < 125; ++i) {
      demo.time.push_back(i / 120.0);
      demo.hand.push_back(demo.shoulder + (demo.object.position - demo.shoulder) * (i / 124.0));
    }
    demos.demos.push_back(demo);
  }
  std::vector<Situation> targets(std::max<std::uint64_t>(1, points / 500));
  for (Situation& t : targets) {
    t.object = {{u(rng), 1.0 + 0.5 * u(rng), 0.5 + u(rng)},
                glm::angleAxis(u(rng), glm::dvec3(0, 1, 0))};
    t.shoulder = {u(rng) * 0.3, 1.4, 0.0};
    t.hand = t.shoulder + glm::dvec3(0, -0.5, 0.1);
  }
  JobPlan plan;
  plan.retarget = make_retarget_plan(demos, targets, {FrameKind::ObjectHand, AxisMode::Up, true});
  return plan;
}

}  // namespace

int main(int argc, char** argv) {
  std::uint64_t min_points = 0;
  std::uint64_t max_points = 0;
  int repeats = 0;
  std::string only;
  try {
    const bench::Options options(argc, argv, "bench_retarget",
                                 {"--min-points", "--max-points", "--repeats", "--backends"});
    min_points = options.count("--min-points", 10'000);
    max_points = options.count("--max-points", 100'000'000);
    repeats = options.repeats();
    only = options.text("--backends", "");
    if (min_points > max_points) {
      throw InputError("--min-points", std::to_string(min_points),
                       "more than --max-points " + std::to_string(max_points));
    }
  } catch (const InputError& e) {
    std::fprintf(stderr, "%s\n", e.what());
    return 2;
  }
  const unsigned threads = resolve_thread_count(0);
  const bench::Limits limits = bench::measure_limits();

  nlohmann::json report = {{"benchmark", "retarget decode"},
                           {"limits", bench::to_json(limits)},
                           {"threads", threads},
                           {"repeats", repeats}};
  std::vector<bench::NamedBackend> backends = bench::benchmark_backends(report, /*ik=*/false);
  if (!bench::keep_backends(backends, only, "bench_retarget")) return 2;

  for (std::uint64_t points = std::max<std::uint64_t>(min_points, 1); points <= max_points;
       points *= 10) {
    const JobPlan plan = make_plan(points);
    nlohmann::json row = {{"points", plan.retarget.point_count()}};
    double cpu_one = 0.0;
    for (const bench::NamedBackend& e : backends) {
      const bench::Timing t = bench::time_job(*e.backend, plan, repeats);
      const double rate = double(plan.retarget.point_count()) / t.wall;
      if (e.name == "cpu-1-thread") cpu_one = rate;
      row[e.name] = {{"wall_seconds", t.wall},
                     {"points_per_s", rate},
                     {"cpu_seconds", t.cpu},
                     {"points_per_cpu_s", double(plan.retarget.point_count()) / t.cpu}};
      row[e.name].update(
          bench::decode_limit(limits, rate, double(plan.retarget.point_count()) / t.cpu));
      if (t.gpu > 0.0) {
        row[e.name]["gpu_seconds"] = t.gpu;
        row[e.name]["gpu_points_per_s"] = double(plan.retarget.point_count()) / t.gpu;
      }
    }
    for (const bench::NamedBackend& e : backends) {
      if (cpu_one > 0.0) {
        row[e.name]["ratio_to_cpu_1_thread"] = row[e.name]["points_per_s"].get<double>() / cpu_one;
      }
    }
    report["sizes"].push_back(row);
    std::fprintf(stderr, "%llu points done\n", static_cast<unsigned long long>(points));
  }
  std::printf("%s\n", report.dump(2).c_str());
  return 0;
}
