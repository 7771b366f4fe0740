// The mass job end to end: a crowd bank of demos x targets x frames with IK, streamed to disk by
// run_job, against its two parts measured in the same run: compute only (every chunk run, output
// discarded) and write only (the same bytes written in the same chunks, compute skipped). Goals:
// peak resident memory under 1 GiB, the whole job within 1.15x of the larger part (compute and
// writing overlap). Prints JSON.
//
//   bench_mass_job [--demos N] [--targets N] [--frames F] [--backend vulkan|cpu] [--dir D]
//
// Defaults: 1000 demos x 1000 targets x 120 frames (1.2e8 frames), the built-in human, Vulkan.
// Results go to a fresh directory under D (default: the system temp dir), deleted at the end.
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "bench_common.hpp"
#include "massreach/defaults.hpp"
#include "massreach/io.hpp"
#include "massreach/skeleton.hpp"
#include "massreach/targets.hpp"

using namespace massreach;
namespace fs = std::filesystem;

namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

long peak_rss_kib() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return usage.ru_maxrss;
}

std::uint64_t bytes_under(const fs::path& dir) {
  std::uint64_t bytes = 0;
  for (const auto& entry : fs::recursive_directory_iterator(dir)) {
    if (entry.is_regular_file()) bytes += entry.file_size();
  }
  return bytes;
}

// `count` demonstrations: the built-in reaches in turn, cut to `frames` samples, each moved by a
// few centimetres so that no two are the same.
DemoSet bank_demos(std::uint64_t count, std::uint32_t frames) {
  const DemoSet built_in = default_demos();
  DemoSet set;
  SplitMix64 rng(5);
  for (std::uint64_t d = 0; d < count; ++d) {
    Demo demo = built_in.demos[d % built_in.demos.size()];
    demo.name += '-';
    demo.name += std::to_string(d);
    demo.time.resize(std::min<std::size_t>(frames, demo.time.size()));
    demo.hand.resize(demo.time.size());
    const glm::dvec3 shift{rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03),
                           rng.uniform(-0.03, 0.03)};
    for (glm::dvec3& p : demo.hand) p += shift;
    demo.object.position += shift;
    set.demos.push_back(demo);
  }
  return set;
}

// The same bytes run_job writes for `plan`'s arrays and clip columns, in the same chunks, from
// buffers filled once: what the disk costs without the compute.
void write_only(const JobPlan& plan, const std::vector<ClipRange>& chunks, const fs::path& dir) {
  const RetargetPlan& rp = plan.retarget;
  const std::uint64_t points = rp.point_count(), clips = rp.clip_count();
  const std::uint64_t dofs = plan.ik->chain.dofs.size();
  fs::create_directories(dir);
  NpyWriter hand(dir / "hand.npy", NpyType::Float32, {points, 3});
  NpyWriter joints(dir / "joints.npy", NpyType::Float32, {points, dofs});
  NpyWriter error(dir / "ik_error.npy", NpyType::Float32, {points});
  NpyWriter status(dir / "ik_status.npy", NpyType::UInt8, {points});
  NpyWriter offsets(dir / "clip_frame_offset.npy", NpyType::UInt64, {clips});
  NpyWriter counts(dir / "clip_ik_status_counts.npy", NpyType::UInt32, {clips, 4});
  NpyWriter flags(dir / "clip_flags.npy", NpyType::UInt8, {clips});
  NpyWriter max_error(dir / "clip_ik_max_error.npy", NpyType::Float32, {clips});
  NpyWriter max_step(dir / "clip_max_joint_step.npy", NpyType::Float32, {clips});
  std::uint64_t max_points = 0;
  for (const ClipRange& range : chunks) {
    const std::uint64_t last = range.first + range.count - 1;
    max_points = std::max(max_points, rp.clip_first_point(last) + rp.clip_frames(last) -
                                          rp.clip_first_point(range.first));
  }
  std::vector<float> floats(max_points * std::max<std::uint64_t>(3, dofs), 0.5f);
  std::vector<std::uint8_t> bytes(max_points, 1);
  std::vector<std::uint64_t> longs;
  std::vector<std::uint32_t> words;
  const std::span<const float> f(floats);
  for (const ClipRange& range : chunks) {
    const std::uint64_t last = range.first + range.count - 1;
    const std::uint64_t n =
        rp.clip_first_point(last) + rp.clip_frames(last) - rp.clip_first_point(range.first);
    hand.write(f.first(n * 3));
    joints.write(f.first(n * dofs));
    error.write(f.first(n));
    status.write(std::span<const std::uint8_t>(bytes).first(n));
    longs.assign(range.count, 0);
    words.assign(range.count * 4, 0);
    offsets.write(std::span<const std::uint64_t>(longs));
    counts.write(std::span<const std::uint32_t>(words));
    flags.write(std::span<const std::uint8_t>(bytes).first(range.count));
    max_error.write(f.first(range.count));
    max_step.write(f.first(range.count));
  }
  for (NpyWriter* w :
       {&hand, &joints, &error, &status, &offsets, &counts, &flags, &max_error, &max_step}) {
    w->finish();
  }
}

}  // namespace

int main(int argc, char** argv) {
  std::uint64_t demo_count = 0, target_count = 0;
  std::uint32_t frames = 0;
  std::string backend_name;
  fs::path base;
  try {
    const bench::Options options(argc, argv, "bench_mass_job",
                                 {"--demos", "--targets", "--frames", "--backend", "--dir"});
    demo_count = options.count("--demos", 1000);
    target_count = options.count("--targets", 1000);
    // The demos are the built-in reaches cut to --frames samples (bank_demos): no longer than the
    // shortest of them.
    std::size_t shortest = SIZE_MAX;
    for (const Demo& d : default_demos().demos) shortest = std::min(shortest, d.time.size());
    const std::uint64_t wanted = options.count("--frames", 120);
    if (wanted > shortest) {
      throw InputError(
          "--frames", std::to_string(wanted),
          "the built-in reaches have at most " + std::to_string(shortest) + " frames each");
    }
    frames = static_cast<std::uint32_t>(wanted);
    backend_name = options.text("--backend", "vulkan");
    if (backend_name != "vulkan" && backend_name != "cpu") {
      throw InputError("--backend", backend_name, "expected vulkan or cpu");
    }
    base = options.text("--dir", fs::temp_directory_path().string());
  } catch (const InputError& e) {
    std::fprintf(stderr, "%s\n", e.what());
    return 2;
  }
  std::string templ = (base / "bench-mass-job-XXXXXX").string();
  if (mkdtemp(templ.data()) == nullptr) {
    std::fprintf(stderr, "bench_mass_job: cannot create a directory under %s\n",
                 base.string().c_str());
    return 1;
  }
  const fs::path dir = templ;

  // The job: the crowd generator's samples within the built-in human's reach, IK on its arm.
  const Skeleton human = default_human();
  ChainModel chain = make_chain(human, "(built-in human)", "RightArm", "RightHand_end");
  apply_default_limits(chain, human);
  const Actor standing{{0.0, kDefaultHumanPelvisHeight, 0.0}, {1.0, 0.0, 0.0, 0.0}};
  TargetSpec spec;
  spec.shell = {0.3, 0.8, 120.0, -30.0, 30.0};
  spec.samples = target_count;
  const TargetSet targets = generate_targets(spec, chain, {standing});
  const RetargetOptions options{FrameKind::ObjectHand, AxisMode::Up, true};
  JobPlan plan;
  plan.retarget = make_retarget_plan(
      bank_demos(demo_count, frames),
      resolve_situations(targets, "(generated)", options.frame, &chain), options);
  plan.ik = IkPlan{chain, IkSettings{},
                   std::vector<glm::dmat4>(targets.targets.size(), chain_base(chain, standing))};

  VulkanOptions vulkan_options;
  vulkan_options.wide_lavapipe_vectors = true;
  std::unique_ptr<Backend> backend =
      backend_name == "cpu" ? make_cpu_backend() : make_vulkan_backend(vulkan_options);
  RunOptions run;
  run.out_dir = dir / "whole";
  const std::vector<ClipRange> chunks = job_chunks(plan, *backend, run);
  // Untimed: lavapipe compiles its shaders and the backend sizes its buffers.
  backend->run(plan, chunks.front());

  nlohmann::json report = {{"benchmark", "mass job"},
                           {"backend", backend->name()},
                           {"device", backend->device_name()},
                           {"demos", demo_count},
                           {"targets", target_count},
                           {"clips", plan.retarget.clip_count()},
                           {"frames", plan.retarget.point_count()},
                           {"chunks", chunks.size()}};

  auto start = Clock::now();
  const RunSummary summary = run_job(plan, *backend, run);
  const double whole = seconds_since(start);
  const std::uint64_t bytes = bytes_under(run.out_dir);
  report["whole"] = {{"seconds", whole},
                     {"frames_per_second", double(summary.points) / whole},
                     {"bytes_written", bytes},
                     {"bytes_per_second", double(bytes) / whole},
                     {"peak_rss_mib", double(peak_rss_kib()) / 1024.0}};
  fs::remove_all(run.out_dir);

  start = Clock::now();
  for (const ClipRange& range : chunks) backend->run(plan, range);
  const double compute = seconds_since(start);
  report["compute_only_seconds"] = compute;

  start = Clock::now();
  write_only(plan, chunks, dir / "write-only");
  const double write = seconds_since(start);
  report["write_only_seconds"] = write;
  report["write_only_bytes"] = bytes_under(dir / "write-only");
  fs::remove_all(dir);

  const double ratio = whole / std::max(compute, write);
  report["whole_over_larger_part"] = ratio;
  report["peak_rss_mib"] = double(peak_rss_kib()) / 1024.0;
  report["goals"] = {{"peak_rss_under_1_gib", peak_rss_kib() < 1024 * 1024},
                     {"whole_within_1.15x_of_larger_part", ratio <= 1.15}};
  std::printf("%s\n", report.dump(2).c_str());
  return 0;
}
