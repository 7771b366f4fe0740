#pragma once
// The virtual human's skeleton and arm chain as the subcommands that need one take them:
// --skeleton (default: the built-in human), --skeleton-units, --chain BASE:EFFECTOR.
#include <string>
#include <utility>

#include "massreach/ik.hpp"
#include "massreach/skeleton.hpp"

namespace massreach::cli {

// The chain named by `chain_arg` (BASE:EFFECTOR), or the right arm of a known naming scheme.
// Throws InputError naming --chain or `file`.
std::pair<std::string, std::string> chain_names(const std::string& chain_arg,
                                                const Skeleton& skeleton, const std::string& file);

struct Arm {
  Skeleton skeleton;
  ChainModel chain;
  std::string skeleton_name;  // the file, or "(built-in human)"
};

// Reads the skeleton (empty path: the built-in human), scales it and builds the chain; limits are
// left at their defaults.
Arm load_arm(const std::string& skeleton_file, double units, const std::string& chain_arg);

}  // namespace massreach::cli
