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
#include <glm/mat3x3.hpp>
#include <glm/mat4x4.hpp>
#include <glm/matrix.hpp>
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
  // Joint speed bound, radians per second: between consecutive frames of a clip a DOF moves at
  // most max_velocity x frame_time.
  double max_velocity = 12.566370614359172;  // 720 degrees per second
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

// Builds the chain from `base` to `effector` (joint names): the rotation channels of the joints
// from the base to the effector's parent, the effector a point. with_effector_rotation also takes
// the effector joint's own rotation channels, last, with no offset after them: the chain's last
// frame is then the effector joint's frame (its wrist, for orientation-aware IK), and its point
// stays where it was. Throws InputError naming `file` and the joint: unknown names (with the
// nearest names suggested), joints not ancestor and descendant, a chain with no rotation channels
// or more than kMaxChainDofs.
ChainModel make_chain(const Skeleton& skeleton, const std::string& file, const std::string& base,
                      const std::string& effector, bool with_effector_rotation = false);

// Sets per-DOF limits and rest values: from a JSON limits file when given, else the human-arm
// defaults for the known naming schemes. Throws InputError naming the file and the field.
void apply_limits(ChainModel& chain, const std::filesystem::path& limits_file);
void apply_default_limits(ChainModel& chain, const Skeleton& skeleton);

// World transform of the root for an actor pose.
glm::dmat4 actor_root(const glm::dvec3& position, const glm::dquat& orientation);

// World transform of the chain's parent frame for an actor pose: actor_root * base_in_root.
glm::dmat4 chain_base(const ChainModel& chain, const Actor& actor);

// A world point in the frame of a chain base (rigid, as chain_base() gives it and
// IkPlan::target_base holds it: its inverse is the transposed rotation), where the solver works.
inline glm::dvec3 in_base_frame(const glm::dmat4& base, const glm::dvec3& world) {
  return glm::transpose(glm::dmat3(base)) * (world - glm::dvec3(base[3]));
}

// Every DOF at its rest value: the pose each clip's first frame starts from.
std::vector<double> rest_posture(const ChainModel& chain);

// Status of one frame (DESIGN.md s.2). "The box" is the frame's feasible set: the joint limits,
// and after a clip's first frame also the velocity bound around the previous frame's posture.
// "The aim" is the target, or beyond the aim radius (0.9999 x chain_reach from the first joint)
// the point at that radius toward it.
enum class IkStatus : std::uint8_t {
  // The target is within the aim radius and |effector - target| <= tolerance (orientation-aware:
  // and the orientation error <= orientation_tolerance).
  Converged = 0,
  // Within the aim radius, not converged and not LimitBound: at the returned posture some motion
  // inside the box still reduces the error (a projected gradient component above the threshold),
  // or no DOF is held on a bound (a stationary point the box does not make, e.g. singular).
  IterationCap = 1,
  // The target lies beyond the aim radius: no posture reaches it; the arm stretches toward it.
  Unreachable = 2,
  // Within the aim radius, not converged, and the box blocks the way: at the returned posture no
  // motion that keeps the box reduces the error to first order. The projected gradient of
  // |aim - effector|^2 / 2 is ~0 (every component below kIkStationarity x reach x error), and at
  // least one DOF sits on a bound with a positive multiplier (the gradient pushes it outward).
  // Orientation-aware, the same test on the weighted residual (|e_p|^2 + w^2 |e_o|^2) / 2, e_o
  // the orientation error's rotation vector and w the orientation weight.
  LimitBound = 3
};
const char* to_string(IkStatus status);

// A swivel preference for the elbow (--elbow, README "Elbow hint"): each iteration's null-space
// term also turns the arm so that the elbow joint moves along `value` (Direction, a unit vector)
// or toward it (Point, metres), both in the chain's base frame. Only the null space of the
// position task carries it, so it moves the elbow without moving the hand.
struct ElbowHint {
  enum class Kind : std::uint8_t { None = 0, Direction = 1, Point = 2 };
  Kind kind = Kind::None;
  std::uint32_t dof = 0;  // the chain's first DOF of the elbow joint: the DOFs before it move it
  glm::dvec3 value{0.0};
};

// The hint `hint` asks for: "" (none), "down" (-Y of the actor's root frame: world down for an
// upright actor), "out" (the root frame's X axis, on the side of the chain's first joint: away
// from the body for skeletons that face +-Z, as the known schemes do) or "X,Y,Z" (a point in the
// actor's root frame, metres). The elbow is the first chain joint named *ForeArm, *Elbow or
// *lowerarm (any case). Throws InputError naming `option` for any other value, a chain without
// such a joint or without DOFs before it, and "out" for a chain on the body's mid-plane.
ElbowHint make_elbow_hint(const ChainModel& chain, const std::string& hint,
                          const std::string& option = "--elbow");

struct IkSettings {
  std::uint32_t max_iterations = 32;
  double tolerance = 1e-5;  // metres
  // Pull toward the frame's warm start (the previous frame's posture; the clip's start on its first
  // frame), per iteration, at full error: free redundant motion stays where it was.
  double null_space_gain = 0.05;
  double max_step = 0.5;  // radians per iteration and DOF
  ElbowHint elbow;        // none: the pull toward the warm start alone
  // The elbow hint's weight against that pull (--elbow-weight): per radian of (anchor - q), the
  // hint's term per metre the elbow moves along it for every reach of arm.
  double elbow_weight = 1.0;
  // Orientation-aware IK (README "Hand orientation"): 0 solves for the position alone (3 rows);
  // > 0 also for the effector's world rotation, its rotation-vector error weighted by this (metres
  // per radian) in 3 more rows. A frame then converges when the position is within `tolerance`
  // and the orientation within `orientation_tolerance`.
  double orientation_weight = 0.0;
  double orientation_tolerance = 1e-3;  // radians
  // Repairs per clip (repair_clip; README "Repairs", --ik-repairs): how many frames the forward
  // pass missed may be solved afresh and the clip re-solved around them. The default, 8, meets
  // issue 6's goal under the velocity bound. With repairs a frame within the velocity bound
  // restarts from the rest posture alone, not from the seeds: clamped into its box, a few degrees
  // wide, they add little that the repairs do not find (README, "The virtual human and IK"); 0
  // keeps every restart, the per-frame solve.
  std::uint32_t repairs = 8;
};

// The posture a frame was solved from, around which its box holds the velocity bound: the previous
// frame's (or the held start's), the next frame's (a repair's backward pass, repair_clip), or
// none, the joint limits alone (a clip's first frame from rest, a repair's anchor).
enum class SolvedFrom : std::uint8_t { Previous, Next, LimitsOnly };

struct FrameSolve {
  double error = 0.0;  // metres, |effector - target| after the solve
  // radians, the angle of q_effector^-1 q_target after the solve (0 when solving position only)
  double orientation_error = 0.0;
  IkStatus status = IkStatus::Converged;
  std::uint32_t iterations = 0;
  SolvedFrom from = SolvedFrom::Previous;
};

// Scratch for one thread: fixed-size, so solving allocates nothing.
struct IkWorkspace {
  std::array<glm::dvec3, kMaxChainDofs> columns;  // Jacobian columns at the current pose
  std::array<glm::dvec3, kMaxChainDofs> joints;   // joint positions during forward kinematics
  std::array<glm::dvec3, kMaxChainDofs> axes;     // rotation axes (orientation-aware solves)
};

// Sum of the link lengths after the first joint, effector offset included: no pose puts the
// effector farther than this from the first joint.
double chain_reach(const ChainModel& chain);

// Effector position for joint values q (radians) with the chain's parent frame at `base`.
glm::dvec3 effector_position(const ChainModel& chain, const glm::dmat4& base,
                             std::span<const double> q);

// World rotation of the chain's last frame for joint values q: the effector's orientation, which
// orientation-aware IK solves for (the effector joint's own frame: make_chain's
// with_effector_rotation, or an effector without rotation channels such as an end site).
glm::dquat effector_rotation(const ChainModel& chain, const glm::dmat4& base,
                             std::span<const double> q);

// The angle (radians, in [0, pi]) of the rotation a^-1 b.
double rotation_angle(const glm::dquat& a, const glm::dquat& b);

// Analytic position Jacobian (3 x dofs, row-major) at q.
void position_jacobian(const ChainModel& chain, const glm::dmat4& base, std::span<const double> q,
                       IkWorkspace& ws, std::span<double> jacobian);

// Solves one frame: q holds the warm start on entry and the solution on return, within the box.
// step_time > 0: seconds since the arm held q, so each DOF stays within max_velocity x step_time
// of it (solve_clip's frames after the first); 0: the joint limits only. Starts from q, and when
// that does not reach the aim, again from the rest posture and kIkSeedStarts fixed postures
// (kIkPositionSeedStarts position-only), all clamped into the box (a restart ends early once it
// stops making progress), keeping the posture with the smallest error; with repairs
// (settings.repairs > 0) and step_time > 0, from the rest posture alone (IkSettings::repairs).
// `base` must be rigid (rotation and translation): the solve runs in the base frame.
FrameSolve solve_frame(const ChainModel& chain, const IkSettings& settings, const glm::dmat4& base,
                       const glm::dvec3& target, std::span<double> q, IkWorkspace& ws,
                       double step_time = 0.0);
// The same with a world orientation target for the effector (effector_rotation), used when
// settings.orientation_weight > 0 (else the position-only solve above, exactly).
FrameSolve solve_frame(const ChainModel& chain, const IkSettings& settings, const glm::dmat4& base,
                       const glm::dvec3& target, const glm::dquat& target_orientation,
                       std::span<double> q, IkWorkspace& ws, double step_time = 0.0);

// LimitBound's stationarity threshold, relative to chain_reach x error (IkStatus); also where a
// position-only descent ends (README, "The virtual human and IK": 3e-3 took 7% of a hard job's
// iterations off 1e-3's; 1e-2 ends descents short of a straight arm's full stretch).
inline constexpr double kIkStationarity = 3e-3;
// The fixed postures a frame is retried from after its warm start and the rest posture: the
// orientation-aware solve's, and the position-only solve's, which rarely converges from the
// fourth (README, "The virtual human and IK").
inline constexpr std::uint32_t kIkSeedStarts = 4;
inline constexpr std::uint32_t kIkPositionSeedStarts = 3;
// Iterations one clip's restarts may take in all (solve_clip; solve_frame alone has no cap):
// bounded work per clip, as on the GPU, where lavapipe ends every loop of an invocation after
// 65535 iterations in all. Each restart is charged max_iterations, whatever it took, so the
// budget's state follows from how many restarts each frame made, which float and double agree
// on far more often than on iteration counts.
inline constexpr std::uint32_t kIkRestartBudget = 2048;
// After a frame's restarts all fail, the clip's next frames restart only once their target is more
// than this x chain_reach from that frame's target (measured: on the hard jobs of the goal test,
// the budget then reaches the frames where restarts find a solution).
inline constexpr double kIkRetryTravel = 0.05;
// A later start replaces the best one only when its error is smaller by more than this fraction:
// errors that tie up to rounding keep the earlier start in float and in double alike.
inline constexpr double kIkTieRelative = 1e-3;

// Solves a clip's frames in order (DESIGN.md s.2), each warm-started from the previous frame's
// solution, the first from `start`: the posture the arm holds before the clip (the rest posture,
// or the previous reach's last pose in a sequence). `targets` are world positions one frame_time
// apart; after the first frame each DOF moves at most max_velocity x frame_time per frame (no
// bound when frame_time <= 0). The clip's restarts share kIkRestartBudget iterations, and pause
// after a frame whose restarts all fail until the target has moved kIkRetryTravel x chain_reach
// from that frame's. Frame f's
// solution goes to joints[f * dofs, (f + 1) * dofs) and its result to solves[f].
// This is the one per-clip solve of the CPU reference: the engine, verification and sequences
// call it.
//
// `follow` (empty, or frames x dofs joint values of another solve of the same clip, e.g. the
// GPU's) makes it verify frame by frame ("teacher forcing"): frame f > 0 starts from follow's
// frame f - 1 instead of this solve's own, with the velocity bound around it, and the restart
// budget and pause are this solve's own along that track; followed values within float rounding of
// a joint limit (1e-6 rad) are taken as on it, as the followed float solve held them. Each frame is
// then the reference's answer to the followed solve's situation, so one float/double fork on a
// frame that does not converge is seen on that frame and does not carry through the rest of the
// clip; a wrong frame still shows on the frame itself.
//
// `orientations` (empty, or one world rotation per frame): the effector's orientation targets,
// solved for when settings.orientation_weight > 0 (then they must be given); ignored at weight 0.
//
// `from` says what `start` is: ClipStart::Rest, a posture the clip may leave at once (frame 0 is
// solved within the joint limits only); ClipStart::Held, the posture the arm held one frame_time
// before frame 0 (a sequence's next reach), so the velocity bound holds from it to frame 0 too.
enum class ClipStart { Rest, Held };
void solve_clip(const ChainModel& chain, const IkSettings& settings, const glm::dmat4& base,
                std::span<const glm::dvec3> targets, double frame_time,
                std::span<const double> start, std::span<double> joints,
                std::span<FrameSolve> solves, IkWorkspace& ws, std::span<const double> follow = {},
                ClipStart from = ClipStart::Rest, std::span<const glm::dquat> orientations = {});

// solve_clip's teacher forcing the other way: each frame f < last solved from follow's frame f + 1
// (as a repair's backward pass solves it), the last from the rest posture: the clip reversed
// through solve_clip, the results in frame order.
void solve_clip_following_next(const ChainModel& chain, const IkSettings& settings,
                               const glm::dmat4& base, std::span<const glm::dvec3> targets,
                               double frame_time, std::span<double> joints,
                               std::span<FrameSolve> solves, IkWorkspace& ws,
                               std::span<const double> follow,
                               std::span<const glm::dquat> orientations = {});

// Repairs a clip that solve_clip solved forward (joints and solves as it left them, `start` and
// `from` as it was given), in place. The forward pass misses a frame (iteration-cap or
// limit-bound) where the path it followed left no solution inside the velocity bound, though one
// exists on another branch. Each such frame F, in order, is solved from the rest posture within
// the joint limits alone (restarts as in solve_frame); if that converges, the frames before F are
// solved backward from it under the velocity bound until one lands within the bound of the forward
// pass's posture one frame earlier (or frame 0 is reached, which must also be within the bound of
// `start` when it is held), and the frames after F forward from it until the path rejoins the old
// one (a frame that converged there lies within the bound of the new posture before it). The
// spliced clip replaces the
// old one only when more of its frames converge, so the velocity bound still holds at every frame.
// A frame F that does not converge from rest pauses repairs until the target has moved
// kIkRetryTravel x chain_reach from F's; so does one whose target lies where the chain's reach map
// (host/cpu/reach_map.hpp) finds no sampled effector position near, without being solved. At
// most settings.repairs splices are tried per clip. The
// iterations of work the final postures do not show (attempts not kept, frames replaced) are added
// to the frame that was repaired, so a clip's iterations still sum to all the work done. Returns
// how many splices were kept. solve_clip calls it (unless it follows). Each stretch is solved as a
// clip of its own from the rest posture, the anchor its first frame (the backward one carrying on
// the anchor's clip state, the forward one a copy of it): the Vulkan backend solves them so,
// on the GPU, and splices them by the same steps (host/cpu/repair.hpp).
std::uint32_t repair_clip(const ChainModel& chain, const IkSettings& settings,
                          const glm::dmat4& base, std::span<const glm::dvec3> targets,
                          double frame_time, std::span<const double> start, ClipStart from,
                          std::span<double> joints, std::span<FrameSolve> solves, IkWorkspace& ws,
                          std::span<const glm::dquat> orientations = {});

// What the engine needs to run IK on every clip: the chain, the settings, and the world transform
// of the chain's parent frame in each target situation.
struct IkPlan {
  ChainModel chain;
  IkSettings settings;
  std::vector<glm::dmat4> target_base;
};

}  // namespace massreach
