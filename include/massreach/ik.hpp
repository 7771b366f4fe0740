#pragma once
// Damped least squares IK for an arm chain (DESIGN.md s.2). Model/Data split: ChainModel is const
// and shared, IkWorkspace is scratch per thread; the algorithms are free functions.
#include <array>
#include <cstdint>
#include <filesystem>
#include <span>
#include <string>
#include <vector>

#include <glm/gtc/quaternion.hpp>
#include <glm/mat4x4.hpp>
#include <glm/vec3.hpp>

#include "massreach/job.hpp"
#include "massreach/skeleton.hpp"

namespace massreach {

inline constexpr std::uint32_t kMaxChainDofs = 16;

// One rotational degree of freedom: translate by `offset` (the joint's BVH offset for its first
// channel, zero for the others), then rotate about local axis `axis` (0 = X, 1 = Y, 2 = Z).
struct ChainDof {
  std::string name;           // "<joint>.<channel>", e.g. "RightArm.Zrotation"
  int joint = -1;             // skeleton joint index
  std::uint32_t channel = 0;  // index into a motion frame
  glm::dvec3 offset{0.0};
  int axis = 0;
  double lower = -3.14159265358979;  // radians
  double upper = 3.14159265358979;
  double rest = 0.0;
};

struct ChainModel {
  std::vector<ChainDof> dofs;
  glm::dvec3 effector_offset{0.0};  // from the last DOF's frame to the effector point
  // Transform from the skeleton root's world frame to the frame the first DOF's offset is in,
  // with every joint outside the chain at the base pose (all channels zero).
  glm::dmat4 base_in_root{1.0};
  int base_joint = -1;
  int effector_joint = -1;
};

// Builds the chain from `base` to `effector` (joint names). Throws InputError naming `file` and the
// joint: unknown names (with the nearest names suggested), joints not ancestor and descendant, a
// chain with no rotation channels or more than kMaxChainDofs.
ChainModel make_chain(const Skeleton& skeleton, const std::string& file, const std::string& base,
                      const std::string& effector);

// Sets per-DOF limits and rest values: from a JSON limits file when given, else the human-arm
// defaults for the known naming schemes. Throws InputError naming the file and the field.
void apply_limits(ChainModel& chain, const std::filesystem::path& limits_file);
void apply_default_limits(ChainModel& chain, const Skeleton& skeleton);

// World transform of the root for an actor pose.
glm::dmat4 actor_root(const glm::dvec3& position, const glm::dquat& orientation);

// World transform of the chain's parent frame for an actor pose: actor_root * base_in_root.
glm::dmat4 chain_base(const ChainModel& chain, const Actor& actor);

// Every DOF at its rest value: the pose each clip's first frame starts from.
std::vector<double> rest_posture(const ChainModel& chain);

// Status of one frame, decided in this order (ik.cpp has the algorithm and the constants):
enum class IkStatus : std::uint8_t {
  // The target is within the aim radius and |effector - target| <= tolerance.
  Converged = 0,
  // Not converged, no DOF frozen at a limit in the last iteration, not stalled: max_iterations ran
  // out while steps still reduced the error.
  IterationCap = 1,
  // The target lies beyond the aim radius (0.9999 x chain_reach from the first joint), whatever
  // the solve did; or, not converged and no DOF frozen, the error stalled: no step reduced it even
  // with the damping at its ceiling.
  Unreachable = 2,
  // Within the aim radius, not converged, and in the last iteration some DOF was frozen: it sat on
  // a limit while the step pushed it outward.
  LimitBound = 3
};
const char* to_string(IkStatus status);

struct IkSettings {
  std::uint32_t max_iterations = 32;
  double tolerance = 1e-5;        // metres
  double null_space_gain = 0.05;  // pull toward the rest posture, per iteration, at full error
  double max_step = 0.5;          // radians per iteration and DOF
};

struct FrameSolve {
  double error = 0.0;  // metres, |effector - target| after the solve
  IkStatus status = IkStatus::Converged;
  std::uint32_t iterations = 0;
};

// Scratch for one thread: fixed-size, so solving allocates nothing.
struct IkWorkspace {
  std::array<glm::dvec3, kMaxChainDofs> columns;  // Jacobian columns at the current pose
  std::array<glm::dvec3, kMaxChainDofs> joints;   // joint positions during forward kinematics
};

// Sum of the link lengths after the first joint, effector offset included: no pose puts the
// effector farther than this from the first joint.
double chain_reach(const ChainModel& chain);

// Effector position for joint values q (radians) with the chain's parent frame at `base`.
glm::dvec3 effector_position(const ChainModel& chain, const glm::dmat4& base,
                             std::span<const double> q);

// Analytic position Jacobian (3 x dofs, row-major) at q.
void position_jacobian(const ChainModel& chain, const glm::dmat4& base, std::span<const double> q,
                       IkWorkspace& ws, std::span<double> jacobian);

// Solves one frame: q holds the warm start on entry and the solution on return, within the limits.
// `base` must be rigid (rotation and translation): the solve runs in the base frame.
FrameSolve solve_frame(const ChainModel& chain, const IkSettings& settings, const glm::dmat4& base,
                       const glm::dvec3& target, std::span<double> q, IkWorkspace& ws);

// Solves a clip's frames in order (DESIGN.md s.2), each warm-started from the previous frame's
// solution, the first from `start`: the posture the arm holds before the clip (the rest posture,
// or the previous reach's last pose in a sequence). `targets` are world positions one frame_time
// apart; frame f's solution goes to joints[f * dofs, (f + 1) * dofs) and its result to solves[f].
// This is the one per-clip solve of the CPU reference: the engine, verification and sequences
// call it.
void solve_clip(const ChainModel& chain, const IkSettings& settings, const glm::dmat4& base,
                std::span<const glm::dvec3> targets, double frame_time,
                std::span<const double> start, std::span<double> joints,
                std::span<FrameSolve> solves, IkWorkspace& ws);

// What the engine needs to run IK on every clip: the chain, the settings, and the world transform
// of the chain's parent frame in each target situation.
struct IkPlan {
  ChainModel chain;
  IkSettings settings;
  std::vector<glm::dmat4> target_base;
};

}  // namespace massreach
