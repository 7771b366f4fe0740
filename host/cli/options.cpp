#include "cli/options.hpp"

#include <cmath>
#include <cstdlib>
#include <string>

#include "massreach/vulkan.hpp"

namespace massreach::cli {

std::unique_ptr<Backend> make_backend(const std::string& backend, const std::string& device,
                                      unsigned threads, std::uint64_t memory_limit, bool ik) {
  if (backend == "cpu") return make_cpu_backend(threads);
  return make_vulkan_backend(
      VulkanOptions{.device = device, .memory_limit = memory_limit, .wide_lavapipe_vectors = ik});
}

void add_backend_options(CLI::App* cmd, BackendArgs& args) {
  cmd->add_option("--backend", args.backend, "Where to compute")
      ->check(CLI::IsMember({"vulkan", "cpu"}))
      ->capture_default_str();
  cmd->add_option("--device", args.device,
                  "Vulkan device by name (substring) or index; default MASSREACH_DEVICE, else the "
                  "best ranked");
  cmd->add_option("--threads", args.threads, "CPU backend threads (0: all cores)");
}

CLI::Option* add_arm_options(CLI::App* cmd, ArmArgs& args) {
  CLI::Option* skeleton = cmd->add_option("--skeleton", args.skeleton,
                                          "BVH file of the virtual human (default: built-in)");
  cmd->add_option("--skeleton-units", args.skeleton_units,
                  "Metres per BVH unit (0.01 for centimetres)")
      ->capture_default_str()
      ->needs(skeleton);
  cmd->add_option("--chain", args.chain, "BASE:EFFECTOR joint names (default: the right arm)");
  cmd->add_option("--limits", args.limits, "massreach.limits/1 JSON of per-DOF limits (degrees)");
  return skeleton;
}

CLI::Option* add_elbow_options(CLI::App* cmd, std::string& elbow, double& weight) {
  CLI::Option* hint = cmd->add_option("--elbow", elbow,
                                      "Elbow swivel preference: down, out, or X,Y,Z, a point in "
                                      "the actor's root frame (metres); default: none");
  cmd->add_option("--elbow-weight", weight,
                  "Weight of --elbow against the pull toward the previous frame's posture")
      ->check(CLI::Validator(
          [](std::string& value) {
            char* end = nullptr;
            const double w = std::strtod(value.c_str(), &end);
            return !value.empty() && *end == '\0' && std::isfinite(w) && w > 0.0
                       ? std::string()
                       : "expected a positive number, found " + value;
          },
          "W > 0"))
      ->capture_default_str()
      ->needs(hint);
  return hint;
}

void set_virtual_human(JobSpec& spec, const ArmArgs& arm, const BodyArgs& body) {
  spec.skeleton_file = arm.skeleton;
  spec.skeleton_units = arm.skeleton_units;
  spec.chain = arm.chain;
  spec.limits_file = arm.limits;
  spec.body_pose = body.pose;
  spec.body_frame = body.chosen_frame();
}

void add_body_options(CLI::App* cmd, BodyArgs& args, CLI::Option* skeleton) {
  CLI::Option* pose =
      cmd->add_option("--body-pose", args.pose,
                      "Pose of the joints the IK does not move: natural (standing) or zero")
          ->check(CLI::IsMember({"natural", "zero"}))
          ->capture_default_str();
  cmd->add_option("--body-frame", args.frame,
                  "Pose the joints the IK does not move as in this frame (from 0) of --skeleton")
      ->each([&args](const std::string&) { args.frame_given = true; })
      ->needs(skeleton)
      ->excludes(pose);
}

}  // namespace massreach::cli
