// massreach sequence: the virtual human reaches for each object in turn, as one continuous clip.
#include <cstdio>
#include <memory>
#include <string>

#include "cli/command.hpp"
#include "cli/options.hpp"
#include "massreach/defaults.hpp"
#include "massreach/error.hpp"
#include "massreach/io.hpp"
#include "massreach/sequence.hpp"

namespace massreach::cli {
namespace {

constexpr double kDegrees = 180.0 / 3.14159265358979323846;

struct SequenceArgs {
  std::string demos;
  std::string objects;
  std::string frame = "object-hand";
  std::string axis = "up";
  bool no_scale = false;
  double blend = 0.0;
  std::string out = "massreach-sequence";
  BackendArgs backend;
  ArmArgs arm;
  BodyArgs body;
  IkSettings settings;
  std::string elbow;
};

int run_sequence(const SequenceArgs& args) {
  if (!(args.blend >= 0.0)) {
    throw InputError("--blend", std::to_string(args.blend), "expected seconds >= 0");
  }
  const DemoSet demos = args.demos.empty() ? default_demos() : read_demos(args.demos);
  const std::string demos_name = args.demos.empty() ? "(built-in)" : args.demos;
  const SequenceSpec spec = read_sequence(args.objects, demos);
  JobSpec human_spec;
  set_virtual_human(human_spec, args.arm, args.body);
  const VirtualHuman human = load_virtual_human(human_spec);
  const ChainModel& chain = human.chain;

  SequenceOptions options;
  options.retarget.frame =
      args.frame == "object-shoulder" ? FrameKind::ObjectShoulder : FrameKind::ObjectHand;
  options.retarget.axis = args.axis == "object" ? AxisMode::Object : AxisMode::Up;
  options.retarget.scale = !args.no_scale;
  options.ik = args.settings;
  options.ik.elbow = make_elbow_hint(chain, args.elbow);
  options.blend_seconds = args.blend;

  const std::unique_ptr<Backend> backend =
      make_backend(args.backend.backend, args.backend.device, args.backend.threads);
  const SequenceResult result = play_sequence(demos, spec, chain, options, *backend, args.objects);
  write_sequence(
      result, demos, spec, human.skeleton, chain, human.body_pose, options,
      {args.out, demos_name, args.objects, backend->name(), backend->device_name(), args.elbow});

  std::uint64_t counts[4] = {0, 0, 0, 0};
  for (const FrameSolve& s : result.solves) ++counts[static_cast<int>(s.status)];
  std::printf("massreach: sequence of %zu reaches, %zu frames at %.4g s (%s, axis %s, %s%s)%s\n",
              result.clips.size(), result.hand.size(), result.frame_time,
              to_string(options.retarget.frame), to_string(options.retarget.axis),
              options.retarget.scale ? "scaled" : "unscaled",
              args.blend > 0.0 ? (", blend " + std::to_string(args.blend) + " s").c_str() : "",
              args.demos.empty() ? " [built-in demo data]" : "");
  std::printf("backend:  decode on %s (%s), IK on the CPU reference\n", backend->name().c_str(),
              backend->device_name().c_str());
  std::printf(
      "ik:       %s, %zu DOFs: converged %llu, iteration cap %llu, unreachable %llu, "
      "limit-bound %llu frames\n",
      human.name.c_str(), chain.dofs.size(), static_cast<unsigned long long>(counts[0]),
      static_cast<unsigned long long>(counts[1]), static_cast<unsigned long long>(counts[2]),
      static_cast<unsigned long long>(counts[3]));
  std::printf("reaches:  #  demo               frames  max step (deg)\n");
  for (std::size_t r = 0; r < result.clips.size(); ++r) {
    const SequenceClip& clip = result.clips[r];
    std::printf("          %-2zu %-18s %6u  %8.3f\n", r, demos.demos[clip.demo].name.c_str(),
                clip.frame_count, clip.max_joint_step * kDegrees);
  }
  std::printf(
      "junctions: after  gap (m)     played gap (m)  effector jump (m)  joint jump (deg)  "
      "within-reach max step (deg)\n");
  for (std::size_t j = 0; j < result.junctions.size(); ++j) {
    const Junction& junction = result.junctions[j];
    std::printf("           %-5zu  %-10.3g  %-14.3g  %-17.3g  %-16.3f  %.3f\n", j, junction.gap,
                junction.played_gap, junction.effector_jump, junction.max_joint_jump * kDegrees,
                junction.max_reach_step * kDegrees);
  }
  std::printf(
      "wrote:    %s/ (clips.json with the junction table, hand.npy, joints.npy, "
      "ik_error.npy, ik_status.npy, sequence.bvh: %zu frames)\n",
      args.out.c_str(), result.hand.size());
  return 0;
}

}  // namespace

Command add_sequence_command(CLI::App& app) {
  auto args = std::make_shared<SequenceArgs>();
  CLI::App* cmd = app.add_subcommand(
      "sequence", "Reach for each object in turn, each reach starting where the last one ended");
  cmd->add_option("--demos", args->demos, "massreach.demos/1 JSON file (default: built-in)");
  cmd->add_option("--objects", args->objects, "massreach.sequence/1 JSON file")->required();
  cmd->add_option("--frame", args->frame, "Coordinate system")
      ->check(CLI::IsMember({"object-shoulder", "object-hand"}))
      ->capture_default_str();
  cmd->add_option("--axis", args->axis, "y axis from the up vector or the object orientation")
      ->check(CLI::IsMember({"up", "object"}))
      ->capture_default_str();
  cmd->add_flag("--no-scale", args->no_scale, "Do not scale by the object distance");
  cmd->add_option("--blend", args->blend,
                  "Seconds over which each next reach is shifted onto the last one's end "
                  "(0: off)")
      ->capture_default_str();
  cmd->add_option("--out", args->out, "Result directory")->capture_default_str();
  add_backend_options(cmd, args->backend);
  add_body_options(cmd, args->body, add_arm_options(cmd, args->arm));
  cmd->add_option("--max-iterations", args->settings.max_iterations, "IK iteration cap per frame")
      ->capture_default_str();
  cmd->add_option("--tolerance", args->settings.tolerance, "IK position tolerance (m)")
      ->capture_default_str();
  cmd->add_option("--ik-repairs", args->settings.repairs,
                  "Frames per reach the forward pass missed that may be solved afresh and the "
                  "reach re-solved around them (0: none, and every frame restarts from the fixed "
                  "postures too)")
      ->capture_default_str();
  add_elbow_options(cmd, args->elbow, args->settings.elbow_weight);
  return {cmd, [args] { return run_sequence(*args); }};
}

}  // namespace massreach::cli
