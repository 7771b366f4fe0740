#pragma once
// The pose of the joints the IK does not move: how the rest of the body stands in a written clip.
// A body pose holds a value for every channel of the skeleton, in BVH frame layout (degrees for
// rotations); the root's channels are left to the actor and the chain's DOFs to the IK.
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include <glm/mat3x3.hpp>

#include "massreach/ik.hpp"
#include "massreach/skeleton.hpp"

namespace massreach {

// The arm chain (BASE, EFFECTOR joint names) of a known naming scheme, right or left side: the
// built-in human (RightArm:RightHand_end), CMU (RightArm:RightHand), and the
// RightCollar/RightShoulder/RightElbow/RightWrist scheme of Boxing_Toes (RightShoulder:RightWrist).
// nullopt for a skeleton of no known scheme.
std::optional<std::pair<std::string, std::string>> known_arm_chain(const Skeleton& skeleton,
                                                                   bool left);

// Writes into `pose` the angles (degrees) of `joint`'s rotation channels, in its own order, that
// turn it by `rotation`. Throws Error when the joint has fewer than three rotation channels and
// `rotation` needs the missing axis.
void set_joint_rotation(const Joint& joint, const glm::dmat3& rotation, std::vector<double>& pose);

// A natural standing pose for the built-in human and the known naming schemes: both arms at the
// default rest posture of their chains (the left one mirrored: hanging at the side, the elbow a
// little bent), the legs turned straight down with the feet kept as in the zero pose, every other
// joint at zero. Other skeletons get the zero pose.
std::vector<double> natural_body_pose(const Skeleton& skeleton);

// Frame `frame` (counted from 0) of `motion`, a motion of `skeleton`. Throws InputError naming
// `file` when the motion has no such frame.
std::vector<double> motion_frame(const Skeleton& skeleton, const Motion& motion,
                                 const std::string& file, std::uint64_t frame);

// Moves the chain's base (base_in_root) to where `body_pose` puts the joints above it, so that IK
// solved in chain_base() and the clip written with that body pose agree. The root's channels do
// not count: the actor places the root.
void follow_body_pose(ChainModel& chain, const Skeleton& skeleton,
                      std::span<const double> body_pose);

}  // namespace massreach
