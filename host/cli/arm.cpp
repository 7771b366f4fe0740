#include "cli/arm.hpp"

#include "massreach/error.hpp"

namespace massreach::cli {

std::pair<std::string, std::string> chain_names(const std::string& chain_arg,
                                                const Skeleton& skeleton, const std::string& file) {
  if (!chain_arg.empty()) {
    const auto colon = chain_arg.find(':');
    if (colon == std::string::npos || colon == 0 || colon + 1 == chain_arg.size()) {
      throw InputError("--chain", chain_arg, "expected BASE:EFFECTOR joint names");
    }
    return {chain_arg.substr(0, colon), chain_arg.substr(colon + 1)};
  }
  for (const auto& [base, effector] :
       {std::pair{"RightArm", "RightHand_end"}, std::pair{"RightArm", "RightHand"},
        std::pair{"RightShoulder", "RightWrist"}}) {
    if (skeleton.find(base) >= 0 && skeleton.find(effector) >= 0) return {base, effector};
  }
  throw InputError(file, "hierarchy", "no known right-arm joint names; give --chain BASE:EFFECTOR");
}

Arm load_arm(const std::string& skeleton_file, double units, const std::string& chain_arg) {
  Arm arm;
  arm.skeleton_name = skeleton_file.empty() ? "(built-in human)" : skeleton_file;
  arm.skeleton = skeleton_file.empty() ? default_human() : read_bvh(skeleton_file).skeleton;
  if (units != 1.0) scale_skeleton(arm.skeleton, units);
  const auto [base, effector] = chain_names(chain_arg, arm.skeleton, arm.skeleton_name);
  arm.chain = make_chain(arm.skeleton, arm.skeleton_name, base, effector);
  return arm;
}

}  // namespace massreach::cli
