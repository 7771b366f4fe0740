// IK frame-solves per second on Vulkan and on the CPU reference (1 thread and all), for the
// built-in human's 7-DOF right arm with the full solver (limits, null-space pull, statuses).
// Prints JSON with the devices and, per job, the fraction of frames within 1 mm and converged, the
// CPU reference's iterations per frame and the lane efficiency they imply on a SIMT device, and
// the limits (bench_common.hpp): the FP32 peak and, for the position-only jobs, the achieved
// GFLOP/s by the kernel's FLOP count at the iterations per frame the IK kernel counted (Vulkan:
// kernel_iterations_per_frame) or the reference's (the CPU backends). Where the repairs ran (a
// clip missed a frame), Vulkan's results carry what they did in the last pass and their share of
// the kernel's iterations and of the wall time ("repairs": VulkanBackend::last_repair_profile,
// every chunk's).
//
//   bench_ik [--clips N] [--repeats R] [--backends a,b,...] [--ik-repairs N]
//
// --ik-repairs sets IkSettings::repairs for every job (default: the default, as retarget's).
//
// --backends keeps only the named ones (vulkan, cpu-1-thread, cpu-all-threads); the ratio to the
// one-thread CPU reference needs cpu-1-thread among them.
//
// Two jobs, N clips each: the built-in demonstrations (120 Hz, 121-145 frames) replayed
// object-hand against N/3 random objects within the arm's reach ("friendly"), and object-shoulder
// against N/3 objects spread within 0.6 m of the shoulder ("hard": many frames out of reach or
// blocked by the limits). Each clip is solved frame by frame, warm-started. Then the friendly job
// again with orientation-aware IK ("friendly-orientation", --orientation-weight 0.3), the
// orientations synthesised (with_rest_orientation: the built-in demos carry none).
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "bench_common.hpp"
#include "massreach/clip_order.hpp"
#include "massreach/defaults.hpp"

using namespace massreach;

namespace {

// Iterations per frame of the reference solver on a sample of the job's clips, and the lane
// efficiency (useful lane-iterations / executed ones) a SIMT device would get on them, clips one
// per lane, `width` consecutive clips per subgroup, in three models: "frame_lockstep" (a frame loop
// around the iteration loop: each frame costs the subgroup its slowest lane's iterations),
// "step_at_a_time" (one loop in which each lane steps its own frames, so the subgroup runs as
// many trips as its slowest lane's iterations over the whole clip) and "queue" (shaders/ik.comp:
// stepped, and a lane whose clip is done takes the next one from the chunk's queue, so one
// subgroup runs the sample until its busiest lane is done). None counts the FK of a restart's
// start or of the best restored (the reference does not report restarts) or the passes between
// the steps. Each once in chunk order and once ("_ordered") in the Vulkan backend's IK order
// (difficulty_order over the sample, which lies within one chunk at bench sizes).
nlohmann::json iteration_profile(const JobPlan& plan) {
  IkWorkspace ws;
  ClipReference clip;
  const std::uint64_t sample = std::min<std::uint64_t>(plan.retarget.clip_count(), 512);
  std::vector<std::vector<std::uint32_t>> per_clip;
  std::uint64_t frames = 0, iterations = 0;
  for (std::uint64_t c = 0; c < sample; ++c) {
    reference_clip(plan, c, ws, clip);
    per_clip.push_back(clip.ik_iterations);
    for (std::uint32_t n : clip.ik_iterations) iterations += n;
    frames += clip.ik_iterations.size();
  }
  nlohmann::json out = {{"sampled_clips", sample},
                        {"reference_iterations_per_frame", double(iterations) / double(frames)}};
  std::vector<std::uint32_t> ik_order;
  difficulty_order(plan, {0, sample}, ik_order);
  std::vector<std::vector<std::uint32_t>> ordered;
  for (std::uint32_t position : ik_order) ordered.push_back(per_clip[position]);
  for (const std::uint32_t width : {8u, 16u, 32u}) {
    for (const auto& [order, lanes] : {std::pair{"", &per_clip}, std::pair{"_ordered", &ordered}}) {
      std::uint64_t lockstep = 0, stepped = 0;
      for (std::uint64_t first = 0; first < lanes->size(); first += width) {
        const std::uint64_t last = std::min<std::uint64_t>(first + width, lanes->size());
        std::size_t longest = 0;
        std::uint64_t slowest_clip = 0;
        for (std::uint64_t c = first; c < last; ++c) {
          longest = std::max(longest, (*lanes)[c].size());
          std::uint64_t clip_iterations = 0;
          for (std::uint32_t n : (*lanes)[c]) clip_iterations += n;
          slowest_clip = std::max(slowest_clip, clip_iterations);
        }
        stepped += slowest_clip * width;
        for (std::size_t f = 0; f < longest; ++f) {
          std::uint32_t slowest = 0;
          for (std::uint64_t c = first; c < last; ++c) {
            if (f < (*lanes)[c].size()) slowest = std::max(slowest, (*lanes)[c][f]);
          }
          lockstep += std::uint64_t{slowest} * width;
        }
      }
      // Each lane takes the queue's next clip once its own is done.
      std::vector<std::uint64_t> lane_busy_until(width, 0);
      for (const std::vector<std::uint32_t>& clip_iterations : *lanes) {
        auto lane = std::min_element(lane_busy_until.begin(), lane_busy_until.end());
        for (std::uint32_t n : clip_iterations) *lane += n;
      }
      const std::uint64_t queued =
          *std::max_element(lane_busy_until.begin(), lane_busy_until.end()) * width;
      const auto efficiency = [&](std::uint64_t executed) {
        return executed == 0 ? 1.0 : double(iterations) / double(executed);
      };
      std::string suffix = "_subgroup_";
      suffix += std::to_string(width);
      suffix += order;
      out["lane_efficiency_frame_lockstep" + suffix] = efficiency(lockstep);
      out["lane_efficiency_step_at_a_time" + suffix] = efficiency(stepped);
      out["lane_efficiency_queue" + suffix] = efficiency(queued);
    }
  }
  return out;
}

// Times one job on every backend and reports it under report["jobs"][name].
void run_job_bench(const std::string& name, const std::string& description, const JobPlan& plan,
                   const std::vector<bench::NamedBackend>& backends, const bench::Limits& limits,
                   int repeats, nlohmann::json& report) {
  nlohmann::json job = {{"description", description},
                        {"clips", plan.retarget.clip_count()},
                        {"frames", plan.retarget.point_count()},
                        {"iterations", iteration_profile(plan)}};
  double cpu_one = 0.0;
  for (const bench::NamedBackend& e : backends) {
    std::uint64_t within = 0, converged = 0, within_degree = 0;
    const bench::Timing t = bench::time_job(*e.backend, plan, repeats, [&](const ChunkResult& r) {
      within += static_cast<std::uint64_t>(
          std::count_if(r.ik_error.begin(), r.ik_error.end(), [](float x) { return x <= 1e-3f; }));
      converged += static_cast<std::uint64_t>(
          std::count(r.ik_status.begin(), r.ik_status.end(), std::uint8_t{0}));
      within_degree += static_cast<std::uint64_t>(
          std::count_if(r.ik_orientation_error.begin(), r.ik_orientation_error.end(),
                        [](float x) { return x <= 0.017453292f; }));
    });
    const double frames = double(plan.retarget.point_count());
    const double rate = frames / t.wall;
    if (e.name == "cpu-1-thread") cpu_one = rate;
    job["results"][e.name] = {{"device", e.backend->device_name()},
                              {"wall_seconds", t.wall},
                              {"frame_solves_per_s", rate},
                              {"cpu_seconds", t.cpu},
                              {"frame_solves_per_cpu_s", frames / t.cpu},
                              {"fraction_within_1mm", double(within) / frames},
                              {"fraction_converged", double(converged) / frames}};
    if (plan.ik->settings.orientation_weight > 0.0) {
      job["results"][e.name]["fraction_orientation_within_1deg"] = double(within_degree) / frames;
    } else {  // bench_common's FLOP count is the position-only solve's: no limit for the 6-row one
      job["results"][e.name].update(bench::ik_limit(
          limits, rate, frames / t.cpu, t.kernel_iterations_per_frame,
          job["iterations"]["reference_iterations_per_frame"].get<double>(), plan.ik->chain));
    }
    if (t.kernel_iterations_per_frame > 0.0) {
      job["results"][e.name]["kernel_iterations_per_frame"] = t.kernel_iterations_per_frame;
    }
    if (t.gpu > 0.0) {
      job["results"][e.name]["gpu_seconds"] = t.gpu;
      job["results"][e.name]["gpu_frame_solves_per_s"] = frames / t.gpu;
    }
    if (nlohmann::json repairs = bench::repairs_json(t, plan.retarget.point_count());
        !repairs.is_null()) {
      job["results"][e.name]["repairs"] = std::move(repairs);
    }
  }
  for (const bench::NamedBackend& e : backends) {
    if (cpu_one > 0.0) {
      job["results"][e.name]["ratio_to_cpu_1_thread"] =
          job["results"][e.name]["frame_solves_per_s"].get<double>() / cpu_one;
    }
  }
  report["jobs"][name] = job;
}

}  // namespace

int main(int argc, char** argv) {
  std::uint64_t clips = 0;
  int repeats = 0;
  std::string only;
  std::uint32_t repairs = 0;
  try {
    const bench::Options options(argc, argv, "bench_ik",
                                 {"--clips", "--repeats", "--backends", "--ik-repairs"});
    clips = options.count("--clips", 12'000);
    repeats = options.repeats();
    only = options.text("--backends", "");
    repairs = options.ik_repairs();
  } catch (const InputError& e) {
    std::fprintf(stderr, "%s\n", e.what());
    return 2;
  }
  const std::uint64_t targets = std::max<std::uint64_t>(1, clips / default_demos().demos.size());
  JobPlan friendly = random_reach_plan(targets, 0, 11);
  JobPlan hard = spread_reach_plan(targets, FrameKind::ObjectShoulder, 0.6, 11);
  friendly.ik->settings.repairs = repairs;
  hard.ik->settings.repairs = repairs;
  const unsigned threads = resolve_thread_count(0);
  const bench::Limits limits = bench::measure_limits();
  nlohmann::json report = {{"benchmark", "ik frame-solves"},
                           {"limits", bench::to_json(limits)},
                           {"chain", "built-in human RightArm:RightHand_end"},
                           {"dofs", friendly.ik->chain.dofs.size()},
                           {"max_iterations", friendly.ik->settings.max_iterations},
                           {"tolerance_m", friendly.ik->settings.tolerance},
                           {"repairs", repairs},
                           {"threads", threads},
                           {"repeats", repeats}};
  std::vector<bench::NamedBackend> backends = bench::benchmark_backends(report, /*ik=*/true);
  if (!bench::keep_backends(backends, only, "bench_ik")) return 2;
  run_job_bench(
      "friendly",
      "object-hand, objects within reach in front of the right shoulder (random_reach_plan)",
      friendly, backends, limits, repeats, report);
  run_job_bench("hard",
                "object-shoulder, objects spread within 0.6 m of the right shoulder "
                "(spread_reach_plan)",
                hard, backends, limits, repeats, report);
  const JobPlan friendly_orientation = with_rest_orientation(friendly, 0.3);
  run_job_bench("friendly-orientation",
                "the friendly job solving for orientation too (--orientation-weight 0.3), "
                "orientations synthesised: the rest posture's, in target 0's frame",
                friendly_orientation, backends, limits, repeats, report);
  std::printf("%s\n", report.dump(2).c_str());
  return 0;
}
