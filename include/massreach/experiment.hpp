#pragma once
// The paper's experiment (Ben Amor et al. 2007, Figure 2): one recorded reach replayed to four new
// object positions under both frames, the virtual human solving each, with the metrics that say
// what the figure shows.
#include <filesystem>
#include <functional>
#include <span>
#include <string>
#include <vector>

#include <glm/mat4x4.hpp>
#include <glm/vec3.hpp>

#include "massreach/backend.hpp"
#include "massreach/engine.hpp"
#include "massreach/ik.hpp"
#include "massreach/job.hpp"
#include "massreach/skeleton.hpp"
#include "massreach/verify.hpp"

namespace massreach {

// How alike two paths of the same length are in shape, sample by sample. Each is centred on its
// mean point and scaled to unit RMS radius first, so position and size do not count.
struct PathShape {
  // RMS distance between the normalised paths, in units of their RMS radius (0: the same shape in
  // the same orientation).
  double normalised_rms = 0.0;
  // The same after the best rotation of the path onto the reference (Horn's quaternion method):
  // the Procrustes distance, 0 for any rotated, scaled and moved copy.
  double procrustes_rms = 0.0;
  double rotation_deg = 0.0;  // the angle of that best rotation
};

// Throws Error when the lengths differ or are below 2.
PathShape compare_path_shape(std::span<const glm::dvec3> path,
                             std::span<const glm::dvec3> reference);

struct ReplayMetrics {
  FrameKind frame = FrameKind::ObjectHand;
  glm::dvec3 object{0.0};
  double start_gap = 0.0;     // m: |replayed start - the virtual human's current hand|
  double end_error = 0.0;     // m: |replayed end - object|, before IK
  double ik_end_error = 0.0;  // m: |effector at the last frame - object|
  PathShape shape;            // replayed path against the demonstration
  PathShape ik_shape;         // the effector's path against the demonstration
  std::uint64_t converged_frames = 0;
  std::uint64_t frames = 0;
};

struct Figure2Result {
  std::vector<ReplayMetrics> replays;  // object-shoulder first, then object-hand; objects in order
  VerifyReport verify[2];              // each frame's job against the CPU reference
  std::string backend;
  std::string device;
};

// The take the experiment's demonstration comes from when none is named: the motion-capture take
// of Debian's assimp-testmodels (centimetres).
inline constexpr const char* kFigure2Take = "/usr/share/assimp/models/BVH/Boxing_Toes.bvh";

struct Figure2Options {
  std::filesystem::path take = kFigure2Take;
  double take_units = 0.01;    // metres per BVH unit of the take
  bool take_required = false;  // false: a missing take falls back to the built-in reach
};

// Everything the experiment is made of, decided before anything runs.
struct Figure2Setup {
  // The demonstration as recorded (take coordinates), one demo. From the take: of the reaches its
  // default segmentation finds, the one that reaches out farthest: the largest gain in distance
  // from the shoulder (where it is at the reach's first frame, the demo's `shoulder`) to the hand,
  // from the first to the last frame; the earliest on a tie. Otherwise the built-in forward reach.
  DemoSet demos;
  bool from_take = false;
  std::string take_file;          // the take read (from_take), else empty
  std::string fallback;           // why the built-in reach is used (empty when from_take)
  std::size_t reach_index = 0;    // which of the take's reaches (from_take)
  std::size_t reaches_found = 0;  // how many the segmentation found (from_take)
  double extension = 0.0;         // m: that gain for the chosen reach

  // The virtual human: the built-in one, standing at the origin facing +Z, natural body pose.
  Skeleton human;
  ChainModel chain;
  std::vector<double> body_pose;
  Actor actor;
  glm::dmat4 base{1.0};
  glm::dvec3 shoulder{0.0};   // the chain's first joint, world
  glm::dvec3 rest_hand{0.0};  // the effector at the rest posture, where every replay should start
  double arm_length = 0.0;    // m: the chain's segments end to end

  // The demonstration placed on the virtual human: turned about the up axis from the
  // demonstrator's facing (the horizontal right-to-left shoulder direction at the reach's first
  // frame) to the virtual human's, scaled by the ratio of their arm lengths (less where that would
  // put the recorded object beyond kFigure2MaxReach x the virtual human's arm length from its
  // shoulder), the demonstrator's shoulder on the virtual human's:
  // placed = shoulder + scale * R (recorded - recorded shoulder).
  double placement_turn_deg = 0.0;
  double placement_scale = 1.0;
  std::vector<glm::dvec3> placed_hand;
  glm::dvec3 placed_object{0.0};  // the demonstration's object as the virtual human sees it

  // The four new object positions: the placed object's direction from the shoulder turned
  // kFigure2SideTurnDeg to the right and left about the up axis, and kFigure2LiftDeg up and down
  // about the horizontal axis across it, at the placed object's distance from the shoulder.
  std::vector<glm::dvec3> objects;
};
inline constexpr double kFigure2SideTurnDeg = 30.0;
inline constexpr double kFigure2LiftDeg = 25.0;
inline constexpr double kFigure2MaxReach = 0.85;

// Reads the take (or falls back, see Figure2Options) and sets the experiment up. Throws InputError
// for a bad take, or a missing one when `take_required`.
Figure2Setup figure2_setup(const Figure2Options& options = {});

// Runs the experiment on `backend` and writes `out_dir` (whole or absent): object-shoulder/ and
// object-hand/ (each a `retarget --ik` result: clips.json, the arrays, bvh/), demo.npy (the placed
// demonstration, float32 [frames, 3]), metrics.json. `before_commit` runs on the staging directory
// before it moves into place (the CLI draws the figure there).
Figure2Result run_figure2(const Figure2Setup& setup, Backend& backend,
                          const std::filesystem::path& out_dir,
                          const std::function<void(const std::filesystem::path&)>& before_commit);

}  // namespace massreach
