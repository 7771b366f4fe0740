#pragma once
// What several subcommands read from their options the same way: the backend, the virtual human's
// skeleton and arm chain.
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "massreach/backend.hpp"
#include "massreach/ik.hpp"
#include "massreach/skeleton.hpp"

namespace massreach::cli {

// "cpu": the CPU reference on `threads` threads (0: all cores); otherwise Vulkan on `device` (a
// name substring or index; empty: MASSREACH_DEVICE, else the best ranked), allocating at most
// `memory_limit` bytes (0: no cap).
std::unique_ptr<Backend> make_backend(const std::string& backend, const std::string& device,
                                      unsigned threads, std::uint64_t memory_limit = 0);

// The skeleton in `file` (empty: the built-in human), converted to metres.
Skeleton load_skeleton(const std::string& file, double metres_per_unit);

// The arm chain `chain_arg` names ("BASE:EFFECTOR"; empty: the right arm of a known naming
// scheme), with the limits of `limits_file` (empty: the human-arm defaults). `skeleton_name` names
// the skeleton in errors.
ChainModel load_chain(const Skeleton& skeleton, const std::string& skeleton_name,
                      const std::string& chain_arg, const std::string& limits_file);

// The pose of the joints the IK does not move (massreach/body_pose.hpp): frame `frame` of the
// skeleton file's own motion when given (it needs a skeleton file: the built-in human has no
// recorded frames), else "natural" or "zero".
std::vector<double> load_body_pose(const Skeleton& skeleton, const std::string& skeleton_file,
                                   const std::string& pose, std::optional<std::uint64_t> frame);

// --backend, --device, --threads as `retarget` documents them.
struct BackendArgs {
  std::string backend = "vulkan";
  std::string device;
  unsigned threads = 0;
};
void add_backend_options(CLI::App* cmd, BackendArgs& args);

// --skeleton, --skeleton-units, --chain, --limits as `retarget` documents them.
struct ArmArgs {
  std::string skeleton;
  double skeleton_units = 1.0;
  std::string chain;
  std::string limits;
};
void add_arm_options(CLI::App* cmd, ArmArgs& args);

}  // namespace massreach::cli
