// The massreach command: retarget demonstrations in bulk, list Vulkan devices.
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <memory>
#include <string>

#include <CLI/CLI.hpp>

#include "massreach/backend.hpp"
#include "massreach/defaults.hpp"
#include "massreach/engine.hpp"
#include "massreach/error.hpp"
#include "massreach/io.hpp"
#include "massreach/vulkan.hpp"

namespace {

using namespace massreach;

// Exit codes, documented in README.md.
constexpr int kExitFailure = 1;
constexpr int kExitBadInput = 2;
constexpr int kExitNoVulkan = 3;
constexpr int kExitVerifyFailed = 4;

struct RetargetArgs {
  std::string demos;
  std::string targets;
  std::string frame = "object-hand";
  std::string axis = "up";
  bool no_scale = false;
  std::string backend = "vulkan";
  std::string device;
  unsigned threads = 0;
  std::string out = "massreach-out";
  bool verify = false;
  std::uint64_t verify_clips = 1000;
  double verify_tolerance = 1e-5;
  std::uint64_t chunk_points = 0;
};

std::unique_ptr<Backend> make_backend(const RetargetArgs& args) {
  if (args.backend == "cpu") return make_cpu_backend(args.threads);
  return make_vulkan_backend(VulkanOptions{.device = args.device});
}

int run_retarget(const RetargetArgs& args) {
  const bool built_in = args.demos.empty() && args.targets.empty();
  if (args.demos.empty() != args.targets.empty()) {
    throw Error("give both --demos and --targets, or neither for the built-in job");
  }
  const DemoSet demos = built_in ? default_demos() : read_demos(args.demos);
  const TargetSet targets = built_in ? default_targets() : read_targets(args.targets);
  const std::string targets_name = built_in ? "(built-in)" : args.targets;

  RetargetOptions options;
  options.frame =
      args.frame == "object-shoulder" ? FrameKind::ObjectShoulder : FrameKind::ObjectHand;
  options.axis = args.axis == "object" ? AxisMode::Object : AxisMode::Up;
  options.scale = !args.no_scale;

  JobPlan plan;
  plan.retarget =
      make_retarget_plan(demos, resolve_situations(targets, targets_name, options.frame), options);

  std::unique_ptr<Backend> backend = make_backend(args);
  RunOptions run;
  run.out_dir = args.out;
  run.demos_file = built_in ? "(built-in)" : args.demos;
  run.targets_file = targets_name;
  run.max_chunk_points = args.chunk_points;
  run.verify_clips = args.verify ? args.verify_clips : 0;
  const RunSummary s = run_job(plan, *backend, run);

  std::printf("massreach: %zu demos x %zu targets -> %llu clips, %llu points (%s, axis %s, %s)%s\n",
              demos.demos.size(), targets.targets.size(), static_cast<unsigned long long>(s.clips),
              static_cast<unsigned long long>(s.points), to_string(options.frame),
              to_string(options.axis), options.scale ? "scaled" : "unscaled",
              built_in ? " [built-in demo data]" : "");
  std::printf("backend:  %s on %s\n", backend->name().c_str(), backend->device_name().c_str());
  std::printf("time:     %.3f s, %.3g points/s, %llu chunk(s)\n", s.seconds,
              static_cast<double>(s.points) / s.seconds, static_cast<unsigned long long>(s.chunks));
  std::printf("flagged:  %llu clip(s) with a degenerate frame (see \"flags\" in clips.json)\n",
              static_cast<unsigned long long>(s.flagged_clips));
  int status = 0;
  if (args.verify) {
    const bool ok = s.verify.hand.max <= args.verify_tolerance;
    std::printf(
        "verify:   %llu clips, %llu points vs CPU reference (double): hand max %.3g m, "
        "mean %.3g m: %s (tolerance %.3g m)\n",
        static_cast<unsigned long long>(s.verify.clips),
        static_cast<unsigned long long>(s.verify.points), s.verify.hand.max, s.verify.hand.mean,
        ok ? "ok" : "FAILED", args.verify_tolerance);
    if (!ok) status = kExitVerifyFailed;
  }
  std::printf("wrote:    %s/ (clips.json, hand.npy)\n", args.out.c_str());
  return status;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"massreach: retarget recorded reaching motions to new targets in bulk"};
  app.require_subcommand(1);

  RetargetArgs args;
  CLI::App* retarget = app.add_subcommand(
      "retarget", "Replay every demonstration against every target (built-in data if none given)");
  retarget->add_option("--demos", args.demos, "massreach.demos/1 JSON file");
  retarget->add_option("--targets", args.targets, "massreach.targets/1 JSON file");
  retarget->add_option("--frame", args.frame, "Coordinate system")
      ->check(CLI::IsMember({"object-shoulder", "object-hand"}))
      ->capture_default_str();
  retarget->add_option("--axis", args.axis, "y axis from the up vector or the object orientation")
      ->check(CLI::IsMember({"up", "object"}))
      ->capture_default_str();
  retarget->add_flag("--no-scale", args.no_scale, "Do not scale by the object distance");
  retarget->add_option("--backend", args.backend, "Where to compute")
      ->check(CLI::IsMember({"vulkan", "cpu"}))
      ->capture_default_str();
  retarget->add_option("--device", args.device,
                       "Vulkan device by name (substring) or index; default MASSREACH_DEVICE, "
                       "else the best ranked");
  retarget->add_option("--threads", args.threads, "CPU backend threads (0: all cores)");
  retarget->add_option("--out", args.out, "Result directory")->capture_default_str();
  retarget->add_flag("--verify", args.verify,
                     "Recompute a sample of clips on the CPU reference and compare");
  retarget->add_option("--verify-clips", args.verify_clips, "Clips to verify")
      ->capture_default_str();
  retarget->add_option("--verify-tolerance", args.verify_tolerance, "Largest hand difference (m)")
      ->capture_default_str();
  retarget->add_option("--chunk-points", args.chunk_points,
                       "Cap on points per chunk (0: the backend's limit)");

  CLI::App* devices = app.add_subcommand(
      "devices", "List Vulkan devices, their limits, and which one massreach would choose");
  devices->add_option("--device", args.device, "Device override to evaluate (name or index)");

  try {
    app.parse(argc, argv);
    if (retarget->parsed()) return run_retarget(args);
    if (devices->parsed()) {
      std::fputs(format_devices(list_vulkan_devices(VulkanOptions{.device = args.device})).c_str(),
                 stdout);
    }
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  } catch (const VulkanUnavailable& e) {
    std::fprintf(stderr, "massreach: Vulkan unavailable: %s\n(--backend cpu runs without it)\n",
                 e.what());
    return kExitNoVulkan;
  } catch (const InputError& e) {
    std::fprintf(stderr, "massreach: error: %s\n", e.what());
    return kExitBadInput;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "massreach: error: %s\n", e.what());
    return kExitFailure;
  }
  return 0;
}
