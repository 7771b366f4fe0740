// massreach retarget: every demonstration replayed against every target, with IK and verification.
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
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
#include "massreach/progress.hpp"
#include "massreach/skeleton.hpp"
#include "massreach/verify.hpp"
#include "massreach/vulkan.hpp"

namespace massreach::cli {
namespace {

struct RetargetArgs {
  std::string demos;
  std::string demos_units = "m";  // when the demos are a BVH take
  std::string targets;
  std::string frame = "object-hand";
  std::string axis = "up";
  bool no_scale = false;
  BackendArgs backend;
  std::string out = "massreach-out";
  bool verify = false;
  std::uint64_t verify_clips = 1000;
  VerifyRules verify_rules;
  std::uint64_t chunk_points = 0;
  std::uint64_t memory_limit = 0;
  // IK
  bool ik = false;
  ArmArgs arm;
  std::string bvh = "8";
  BodyArgs body;
  IkSettings settings;
  std::string elbow;
  // The mass job
  std::optional<std::string> outputs;  // unset: all that apply
  std::string shard;                   // empty: the whole job
  bool quiet = false;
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
  // --demos needs --targets (add_retarget_options); --targets alone replays the built-in demos
  // (the main job: the built-in demos against a generated crowd target set).
  const bool built_in = args.demos.empty();
  JobSpec spec;
  spec.demos_file = args.demos;
  spec.demos_units = args.demos_units;
  spec.targets_file = args.targets;
  spec.options.frame =
      args.frame == "object-shoulder" ? FrameKind::ObjectShoulder : FrameKind::ObjectHand;
  spec.options.axis = args.axis == "object" ? AxisMode::Object : AxisMode::Up;
  spec.options.scale = !args.no_scale;
  spec.ik = args.ik;
  set_virtual_human(spec, args.arm, args.body);
  spec.settings = args.settings;
  spec.elbow = args.elbow;
  const PreparedJob job = prepare_job(spec);
  const JobPlan& plan = job.plan;
  const RetargetOptions& options = spec.options;
  RunOptions run;
  run.spec = &spec;
  if (args.ik) {
    run.target_actors = job.actors;
    run.skeleton = &*job.skeleton;
    run.bvh_clips = bvh_count(args.bvh);
    run.body_pose = job.body_pose;
  }
  std::optional<ReferenceCheck> check;
  if (args.verify) run.verify = &check.emplace(job, args.verify_clips, args.verify_rules);

  std::unique_ptr<Backend> backend =
      make_backend(args.backend.backend, args.backend.device, args.backend.threads,
                   args.memory_limit, plan.ik.has_value());
  run.out_dir = args.out;
  run.max_chunk_points = args.chunk_points;
  if (args.outputs) run.outputs = parse_outputs(*args.outputs, plan.ik.has_value());
  if (!args.shard.empty()) run.shard = parse_shard(args.shard);
  ProgressPrinter progress(stderr, isatty(fileno(stderr)) != 0);
  if (!args.quiet) run.progress = [&](const ProgressUpdate& p) { progress.update(p); };
  const RunSummary s = run_job(plan, *backend, run);
  progress.finish();
  std::string shard_note;
  if (!args.shard.empty()) {
    shard_note += " [shard ";
    shard_note += args.shard;
    shard_note += "]";
  }

  std::printf(
      "massreach: %zu demos x %zu targets -> %llu clips, %llu points (%s, axis %s, %s)%s%s\n",
      job.demos.demos.size(), job.targets.targets.size(), static_cast<unsigned long long>(s.clips),
      static_cast<unsigned long long>(s.points), to_string(options.frame), to_string(options.axis),
      options.scale ? "scaled" : "unscaled", built_in ? " [built-in demo data]" : "",
      shard_note.c_str());
  std::printf("backend:  %s on %s\n", backend->name().c_str(), backend->device_name().c_str());
  std::printf("time:     %.3f s, %.3g points/s, %llu chunk(s)\n", s.seconds,
              static_cast<double>(s.points) / s.seconds, static_cast<unsigned long long>(s.chunks));
  std::printf("flagged:  %llu clip(s) with a degenerate frame (see clip_flags.npy)\n",
              static_cast<unsigned long long>(s.flagged_clips));
  if (plan.ik) {
    std::printf(
        "ik:       %s, chain %s -> %s, %zu DOFs: converged %llu, iteration cap %llu, "
        "unreachable %llu, limit-bound %llu frames; largest joint step %.3g deg/frame\n",
        job.skeleton_name.c_str(), job.skeleton->joints[job.chain->base_joint].name.c_str(),
        job.skeleton->joints[job.chain->effector_joint].name.c_str(), job.chain->dofs.size(),
        static_cast<unsigned long long>(s.status_counts[0]),
        static_cast<unsigned long long>(s.status_counts[1]),
        static_cast<unsigned long long>(s.status_counts[2]),
        static_cast<unsigned long long>(s.status_counts[3]), glm::degrees(s.max_joint_step));
    const std::uint64_t missed = s.status_counts[1] + s.status_counts[3];
    if (plan.ik->settings.repairs == 0 && missed > 0) {
      std::printf(
          "          %llu frames missed (iteration cap, limit-bound): --ik-repairs %u (the "
          "default) may converge those that the velocity bound keeps from a solution on another "
          "branch\n",
          static_cast<unsigned long long>(missed), IkSettings{}.repairs);
    }
    if (plan.ik->settings.orientation_weight > 0.0) {
      std::printf(
          "orient:   weight %g m/rad: orientation error mean %.3g deg, largest %.3g deg "
          "(ik_orientation_error.npy)\n",
          plan.ik->settings.orientation_weight,
          glm::degrees(s.points > 0 ? s.sum_orientation_error / double(s.points) : 0.0),
          glm::degrees(s.max_orientation_error));
    }
  }
  int status = 0;
  if (check) {
    print_report(check->report(), "CPU reference (double, independent)",
                 backend->name() + " on " + backend->device_name());
    if (!check->report().passed()) status = kExitVerifyFailed;
  }
  const OutputSelection written = written_outputs(plan, run);
  std::string files = "clips.json";
  for (const auto& [wanted, name] :
       {std::pair{written.hand, ", hand.npy"}, std::pair{written.joints, ", joints.npy"},
        std::pair{written.ik_error, ", ik_error.npy"},
        std::pair{written.ik_status, ", ik_status.npy"},
        std::pair{
            written.ik_orientation_error && plan.ik && plan.ik->settings.orientation_weight > 0.0,
            ", ik_orientation_error.npy"}}) {
    if (wanted) files += name;
  }
  files += ", clip_*.npy";
  std::printf("wrote:    %s/ (%s", args.out.c_str(), files.c_str());
  if (s.bvh_written > 0) {
    std::printf(", %llu BVH clip(s) in bvh/", static_cast<unsigned long long>(s.bvh_written));
  }
  std::printf(")\n");
  return status;
}

// Options that mean nothing without another one are refused (exit 2) rather than ignored.
void add_retarget_options(CLI::App* cmd, RetargetArgs& args) {
  CLI::Option* demos = cmd->add_option("--demos", args.demos,
                                       "massreach.demos/1 JSON file, or a BVH take cut into "
                                       "reaches by the default rules of `massreach segment`");
  cmd->add_option("--demos-units", args.demos_units,
                  "With a BVH take: metres per unit (m, cm, mm, inch or a number)")
      ->capture_default_str()
      ->needs(demos);
  CLI::Option* targets =
      cmd->add_option("--targets", args.targets, "massreach.targets/1 JSON file");
  demos->needs(targets);
  cmd->add_option("--frame", args.frame, "Coordinate system")
      ->check(CLI::IsMember({"object-shoulder", "object-hand"}))
      ->capture_default_str();
  cmd->add_option("--axis", args.axis, "y axis from the up vector or the object orientation")
      ->check(CLI::IsMember({"up", "object"}))
      ->capture_default_str();
  cmd->add_flag("--no-scale", args.no_scale, "Do not scale by the object distance");
  add_backend_options(cmd, args.backend);
  cmd->add_option("--out", args.out, "Result directory")->capture_default_str();
  CLI::Option* verify = cmd->add_flag(
      "--verify", args.verify, "Recompute a sample of clips on the CPU reference and compare");
  cmd->add_option("--verify-clips", args.verify_clips, "Clips to verify")
      ->capture_default_str()
      ->needs(verify);
  const std::vector<CLI::Option*> rules = add_verify_rules(cmd, args.verify_rules);
  for (CLI::Option* rule : rules) rule->needs(verify);
  cmd->add_option("--chunk-points", args.chunk_points,
                  "Cap on points per chunk (0: the backend's limit)");
  cmd->add_option("--memory-limit", args.memory_limit,
                  "Most bytes of Vulkan memory to use; chunks shrink to fit (0: no cap)");
  CLI::Option* ik = cmd->add_flag("--ik", args.ik, "Solve the arm's joint angles for every frame");
  // Only the hand rule applies without IK.
  for (std::size_t r = 1; r < rules.size(); ++r) rules[r]->needs(ik);
  CLI::Option* skeleton = add_arm_options(cmd, args.arm);
  cmd->add_option("--bvh", args.bvh, "BVH clips to write with --ik: all or the first N")
      ->capture_default_str()
      ->needs(ik);
  add_body_options(cmd, args.body, skeleton);
  cmd->add_option("--max-iterations", args.settings.max_iterations, "IK iteration cap per frame")
      ->capture_default_str()
      ->needs(ik);
  cmd->add_option("--tolerance", args.settings.tolerance, "IK position tolerance (m)")
      ->capture_default_str()
      ->needs(ik);
  cmd->add_option(
         "--ik-repairs", args.settings.repairs,
         "Frames per clip the forward pass missed that may be solved afresh and the clip "
         "re-solved around them (0: none, and every frame restarts from the fixed postures too)")
      ->capture_default_str()
      ->needs(ik);
  add_elbow_options(cmd, args.elbow, args.settings.elbow_weight)->needs(ik);
  cmd->add_option("--orientation-weight", args.settings.orientation_weight,
                  "Solve the hand's orientation too (the demos' hand_orientation), its error "
                  "weighted by W metres per radian; 0: position only")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber)
      ->needs(ik);
  cmd->add_option("--orientation-tolerance", args.settings.orientation_tolerance,
                  "IK orientation tolerance (rad), with --orientation-weight")
      ->capture_default_str()
      ->check(CLI::PositiveNumber)
      ->needs(ik);
  cmd->add_option("--outputs", args.outputs,
                  "Per-frame arrays to write: hand,joints,ik_error,ik_status,ik_orientation_error "
                  "(default: all that apply)");
  cmd->add_option("--shard", args.shard,
                  "I/N: compute only the I-th (from 0) of N slices of the clips (massreach merge "
                  "joins them)");
  cmd->add_flag("--quiet", args.quiet, "No progress output");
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
