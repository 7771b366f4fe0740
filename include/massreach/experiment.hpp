#pragma once
// The paper's experiment (Ben Amor et al. 2007, Figure 2): one recorded reach replayed to four new
// object positions under both frames, the virtual human solving each, with the metrics that say
// what the figure shows.
#include <filesystem>
#include <functional>
#include <span>
#include <vector>

#include <glm/vec3.hpp>

#include "massreach/backend.hpp"
#include "massreach/engine.hpp"
#include "massreach/job.hpp"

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

// The four object positions, the demonstration (the built-in forward reach) and the virtual human
// (the built-in one, standing at the origin) of the experiment.
std::vector<glm::dvec3> figure2_objects();

// Runs the experiment on `backend` and writes `out_dir` (whole or absent): object-shoulder/ and
// object-hand/ (each a `retarget --ik` result: clips.json, the arrays, bvh/), demo.npy (float32
// [frames, 3]), metrics.json. `before_commit` runs on the staging directory before it moves into
// place (the CLI draws the figure there).
Figure2Result run_figure2(Backend& backend, const std::filesystem::path& out_dir,
                          const std::function<void(const std::filesystem::path&)>& before_commit);

}  // namespace massreach
