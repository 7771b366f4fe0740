// massreach retarget: every demonstration replayed against every target, with IK and verification.
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <optional>
#include <string>

#include <glm/trigonometric.hpp>

#include "cli/command.hpp"
#include "cli/options.hpp"
#include "massreach/backend.hpp"
#include "massreach/body_pose.hpp"
#include "massreach/defaults.hpp"
#include "massreach/engine.hpp"
#include "massreach/error.hpp"
#include "massreach/io.hpp"
#include "massreach/skeleton.hpp"
#include "massreach/vulkan.hpp"

namespace massreach::cli {
namespace {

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
  double verify_ik_tolerance = 1e-4;
  std::uint64_t chunk_points = 0;
  std::uint64_t memory_limit = 0;
  // IK
  bool ik = false;
  std::string skeleton;
  double skeleton_units = 1.0;
  std::string chain;
  std::string limits;
  std::string bvh = "8";
  std::string body_pose = "natural";
  std::uint64_t body_frame = 0;
  bool body_frame_given = false;
  IkSettings settings;
};

std::uint64_t bvh_count(const std::string& value) {
  if (value == "all") return kAllClips;
  // Digits only: strtoull would also take a sign or spaces.
  if (value.empty() || value.find_first_not_of("0123456789") != std::string::npos) {
    throw InputError("--bvh", value, "expected all or a count");
  }
  return std::strtoull(value.c_str(), nullptr, 10);
}

int run_retarget(const RetargetArgs& args) {
  // --demos and --targets need each other (add_retarget_options).
  const bool built_in = args.demos.empty();
  const DemoSet demos = built_in ? default_demos() : read_demos(args.demos);
  const TargetSet targets = built_in ? default_targets() : read_targets(args.targets);
  const std::string targets_name = built_in ? "(built-in)" : args.targets;

  // The virtual human: the given skeleton, or the built-in one when IK runs or the built-in
  // targets need its shoulder and hand.
  std::optional<Skeleton> skeleton;
  std::optional<ChainModel> chain;
  std::vector<double> body_pose;
  const std::string skeleton_name = args.skeleton.empty() ? "(built-in human)" : args.skeleton;
  if (!args.skeleton.empty() || args.ik || built_in) {
    skeleton = load_skeleton(args.skeleton, args.skeleton_units);
    chain = load_chain(*skeleton, skeleton_name, args.chain, args.limits);
    body_pose =
        load_body_pose(*skeleton, args.skeleton, args.body_pose,
                       args.body_frame_given ? std::optional(args.body_frame) : std::nullopt);
    follow_body_pose(*chain, *skeleton, body_pose);
  }

  RetargetOptions options;
  options.frame =
      args.frame == "object-shoulder" ? FrameKind::ObjectShoulder : FrameKind::ObjectHand;
  options.axis = args.axis == "object" ? AxisMode::Object : AxisMode::Up;
  options.scale = !args.no_scale;

  JobPlan plan;
  plan.retarget = make_retarget_plan(
      demos, resolve_situations(targets, targets_name, options.frame, chain ? &*chain : nullptr),
      options);
  RunOptions run;
  if (args.ik) {
    IkPlan ik{*chain, args.settings, {}};
    for (const Target& target : targets.targets) {
      const Actor actor = target.actor.value_or(Actor{});
      ik.target_base.push_back(chain_base(*chain, actor));
      run.target_actors.push_back(actor);
    }
    plan.ik = std::move(ik);
    run.skeleton = &*skeleton;
    run.bvh_clips = bvh_count(args.bvh);
    run.body_pose = body_pose;
  }

  std::unique_ptr<Backend> backend =
      make_backend(args.backend, args.device, args.threads, args.memory_limit);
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
  if (plan.ik) {
    std::printf(
        "ik:       %s, chain %s -> %s, %zu DOFs: converged %llu, iteration cap %llu, "
        "unreachable %llu, limit-bound %llu frames; largest joint step %.3g deg/frame\n",
        skeleton_name.c_str(), skeleton->joints[chain->base_joint].name.c_str(),
        skeleton->joints[chain->effector_joint].name.c_str(), chain->dofs.size(),
        static_cast<unsigned long long>(s.status_counts[0]),
        static_cast<unsigned long long>(s.status_counts[1]),
        static_cast<unsigned long long>(s.status_counts[2]),
        static_cast<unsigned long long>(s.status_counts[3]), glm::degrees(s.max_joint_step));
  }
  int status = 0;
  if (args.verify) {
    const VerifyReport& v = s.verify;
    bool ok = v.hand.max <= args.verify_tolerance;
    std::printf(
        "verify:   %llu clips, %llu points vs CPU reference (double): hand max %.3g m, "
        "mean %.3g m (tolerance %.3g m)\n",
        static_cast<unsigned long long>(v.clips), static_cast<unsigned long long>(v.points),
        v.hand.max, v.hand.mean, args.verify_tolerance);
    if (plan.ik) {
      ok = ok && v.effector.max <= args.verify_ik_tolerance;
      std::printf(
          "          effector max %.3g m, mean %.3g m (tolerance %.3g m); joints max %.3g "
          "rad; statuses agree on %.4f%% of frames\n",
          v.effector.max, v.effector.mean, args.verify_ik_tolerance, v.joints.max,
          100.0 * static_cast<double>(v.status_matches) /
              static_cast<double>(std::max<std::uint64_t>(1, v.points)));
    }
    std::printf("verify:   %s\n", ok ? "ok" : "FAILED");
    if (!ok) status = kExitVerifyFailed;
  }
  std::printf("wrote:    %s/ (clips.json, hand.npy%s", args.out.c_str(),
              plan.ik ? ", joints.npy, ik_error.npy, ik_status.npy" : "");
  if (s.bvh_written > 0) {
    std::printf(", %llu BVH clip(s) in bvh/", static_cast<unsigned long long>(s.bvh_written));
  }
  std::printf(")\n");
  return status;
}

// Options that mean nothing without another one are refused (exit 2) rather than ignored.
void add_retarget_options(CLI::App* cmd, RetargetArgs& args) {
  CLI::Option* demos = cmd->add_option("--demos", args.demos, "massreach.demos/1 JSON file");
  CLI::Option* targets =
      cmd->add_option("--targets", args.targets, "massreach.targets/1 JSON file");
  demos->needs(targets);
  targets->needs(demos);
  cmd->add_option("--frame", args.frame, "Coordinate system")
      ->check(CLI::IsMember({"object-shoulder", "object-hand"}))
      ->capture_default_str();
  cmd->add_option("--axis", args.axis, "y axis from the up vector or the object orientation")
      ->check(CLI::IsMember({"up", "object"}))
      ->capture_default_str();
  cmd->add_flag("--no-scale", args.no_scale, "Do not scale by the object distance");
  cmd->add_option("--backend", args.backend, "Where to compute")
      ->check(CLI::IsMember({"vulkan", "cpu"}))
      ->capture_default_str();
  cmd->add_option("--device", args.device,
                  "Vulkan device by name (substring) or index; default MASSREACH_DEVICE, else the "
                  "best ranked");
  cmd->add_option("--threads", args.threads, "CPU backend threads (0: all cores)");
  cmd->add_option("--out", args.out, "Result directory")->capture_default_str();
  CLI::Option* verify = cmd->add_flag(
      "--verify", args.verify, "Recompute a sample of clips on the CPU reference and compare");
  cmd->add_option("--verify-clips", args.verify_clips, "Clips to verify")
      ->capture_default_str()
      ->needs(verify);
  cmd->add_option("--verify-tolerance", args.verify_tolerance, "Largest hand difference (m)")
      ->capture_default_str()
      ->needs(verify);
  CLI::Option* verify_ik_tolerance =
      cmd->add_option("--verify-ik-tolerance", args.verify_ik_tolerance,
                      "Largest effector difference (m)")
          ->capture_default_str()
          ->needs(verify);
  cmd->add_option("--chunk-points", args.chunk_points,
                  "Cap on points per chunk (0: the backend's limit)");
  cmd->add_option("--memory-limit", args.memory_limit,
                  "Most bytes of Vulkan memory to use; chunks shrink to fit (0: no cap)");
  CLI::Option* ik = cmd->add_flag("--ik", args.ik, "Solve the arm's joint angles for every frame");
  verify_ik_tolerance->needs(ik);
  CLI::Option* skeleton = cmd->add_option("--skeleton", args.skeleton,
                                          "BVH file of the virtual human (default: built-in)");
  cmd->add_option("--skeleton-units", args.skeleton_units,
                  "Metres per BVH unit (0.01 for centimetres)")
      ->capture_default_str()
      ->needs(skeleton);
  cmd->add_option("--chain", args.chain, "BASE:EFFECTOR joint names (default: the right arm)");
  cmd->add_option("--limits", args.limits, "massreach.limits/1 JSON of per-DOF limits (degrees)");
  cmd->add_option("--bvh", args.bvh, "BVH clips to write with --ik: all or the first N")
      ->capture_default_str()
      ->needs(ik);
  CLI::Option* body_pose =
      cmd->add_option("--body-pose", args.body_pose,
                      "Pose of the joints the IK does not move: natural (standing) or zero")
          ->check(CLI::IsMember({"natural", "zero"}))
          ->capture_default_str();
  cmd->add_option("--body-frame", args.body_frame,
                  "Pose the joints the IK does not move as in this frame (from 0) of --skeleton")
      ->each([&args](const std::string&) { args.body_frame_given = true; })
      ->needs(skeleton)
      ->excludes(body_pose);
  cmd->add_option("--max-iterations", args.settings.max_iterations, "IK iteration cap per frame")
      ->capture_default_str()
      ->needs(ik);
  cmd->add_option("--tolerance", args.settings.tolerance, "IK position tolerance (m)")
      ->capture_default_str()
      ->needs(ik);
}

}  // namespace

Command add_retarget_command(CLI::App& app) {
  auto args = std::make_shared<RetargetArgs>();
  CLI::App* cmd = app.add_subcommand(
      "retarget", "Replay every demonstration against every target (built-in data if none given)");
  add_retarget_options(cmd, *args);
  return {cmd, [args] { return run_retarget(*args); }};
}

}  // namespace massreach::cli
