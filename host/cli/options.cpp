#include "cli/options.hpp"

#include <utility>

#include "massreach/body_pose.hpp"
#include "massreach/error.hpp"
#include "massreach/vulkan.hpp"

namespace massreach::cli {

std::unique_ptr<Backend> make_backend(const std::string& backend, const std::string& device,
                                      unsigned threads, std::uint64_t memory_limit) {
  if (backend == "cpu") return make_cpu_backend(threads);
  return make_vulkan_backend(VulkanOptions{.device = device, .memory_limit = memory_limit});
}

Skeleton load_skeleton(const std::string& file, double metres_per_unit) {
  Skeleton skeleton = file.empty() ? default_human() : read_bvh(file).skeleton;
  if (metres_per_unit != 1.0) scale_skeleton(skeleton, metres_per_unit);
  return skeleton;
}

namespace {

// The chain the user named, or the arm of a known naming scheme.
std::pair<std::string, std::string> chain_names(const std::string& chain_arg,
                                                const Skeleton& skeleton, const std::string& file) {
  if (!chain_arg.empty()) {
    const auto colon = chain_arg.find(':');
    if (colon == std::string::npos || colon == 0 || colon + 1 == chain_arg.size()) {
      throw InputError("--chain", chain_arg, "expected BASE:EFFECTOR joint names");
    }
    return {chain_arg.substr(0, colon), chain_arg.substr(colon + 1)};
  }
  if (auto names = known_arm_chain(skeleton, false)) return *names;
  throw InputError(file, "hierarchy", "no known right-arm joint names; give --chain BASE:EFFECTOR");
}

}  // namespace

ChainModel load_chain(const Skeleton& skeleton, const std::string& skeleton_name,
                      const std::string& chain_arg, const std::string& limits_file) {
  const auto [base, effector] = chain_names(chain_arg, skeleton, skeleton_name);
  ChainModel chain = make_chain(skeleton, skeleton_name, base, effector);
  if (limits_file.empty()) {
    apply_default_limits(chain, skeleton);
  } else {
    apply_limits(chain, limits_file);
  }
  return chain;
}

std::vector<double> load_body_pose(const Skeleton& skeleton, const std::string& skeleton_file,
                                   const std::string& pose, std::optional<std::uint64_t> frame) {
  if (frame) {
    if (skeleton_file.empty()) {
      throw InputError("--body-frame", std::to_string(*frame),
                       "needs --skeleton: the built-in human has no recorded frames");
    }
    return motion_frame(skeleton, read_bvh(skeleton_file).motion, skeleton_file, *frame);
  }
  if (pose == "natural") return natural_body_pose(skeleton);
  return std::vector<double>(skeleton.channel_count, 0.0);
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

void add_arm_options(CLI::App* cmd, ArmArgs& args) {
  cmd->add_option("--skeleton", args.skeleton, "BVH file of the virtual human (default: built-in)");
  cmd->add_option("--skeleton-units", args.skeleton_units,
                  "Metres per BVH unit (0.01 for centimetres)")
      ->capture_default_str();
  cmd->add_option("--chain", args.chain, "BASE:EFFECTOR joint names (default: the right arm)");
  cmd->add_option("--limits", args.limits, "massreach.limits/1 JSON of per-DOF limits (degrees)");
}

}  // namespace massreach::cli
