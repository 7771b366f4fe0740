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
#include "massreach/plan.hpp"
#include "massreach/skeleton.hpp"

namespace massreach::cli {

// "cpu": the CPU reference on `threads` threads (0: all cores); otherwise Vulkan on `device` (a
// name substring or index; empty: MASSREACH_DEVICE, else the best ranked), allocating at most
// `memory_limit` bytes (0: no cap), for a job that solves IK on it or not
// (VulkanOptions::wide_lavapipe_vectors).
std::unique_ptr<Backend> make_backend(const std::string& backend, const std::string& device,
                                      unsigned threads, std::uint64_t memory_limit = 0,
                                      bool ik = false);

// The skeleton, chain and body pose come from the library: load_skeleton(), load_chain(),
// load_body_pose() (massreach/plan.hpp).

// --backend, --device, --threads as `retarget` documents them.
struct BackendArgs {
  std::string backend = "vulkan";
  std::string device;
  unsigned threads = 0;
};
void add_backend_options(CLI::App* cmd, BackendArgs& args);

// --skeleton, --skeleton-units, --chain, --limits as `retarget` documents them. Returns the
// --skeleton option, which others may need.
struct ArmArgs {
  std::string skeleton;
  double skeleton_units = 1.0;
  std::string chain;
  std::string limits;
};
CLI::Option* add_arm_options(CLI::App* cmd, ArmArgs& args);

// --body-pose, --body-frame as `retarget` documents them; --body-frame needs `skeleton`.
struct BodyArgs {
  std::string pose = "natural";
  std::uint64_t frame = 0;
  bool frame_given = false;
  std::optional<std::uint64_t> chosen_frame() const {
    return frame_given ? std::optional(frame) : std::nullopt;
  }
};
void add_body_options(CLI::App* cmd, BodyArgs& args, CLI::Option* skeleton);

// --elbow and --elbow-weight as `retarget` documents them (make_elbow_hint resolves the value
// against the chain). Returns --elbow.
CLI::Option* add_elbow_options(CLI::App* cmd, std::string& elbow, double& weight);

// The virtual human the arm and body options describe, into the spec's fields for it
// (load_virtual_human() reads them).
void set_virtual_human(JobSpec& spec, const ArmArgs& arm, const BodyArgs& body);

}  // namespace massreach::cli
