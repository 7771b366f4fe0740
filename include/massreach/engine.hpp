#pragma once
// Runs a prepared job chunk by chunk on a backend and writes the result directory (DESIGN.md s.4).
#include <cstdint>
#include <filesystem>
#include <limits>
#include <string>
#include <vector>

#include "massreach/backend.hpp"
#include "massreach/skeleton.hpp"

namespace massreach {

inline constexpr std::uint64_t kAllClips = std::numeric_limits<std::uint64_t>::max();

struct RunOptions {
  std::filesystem::path out_dir;
  std::string demos_file;    // recorded in clips.json
  std::string targets_file;  // recorded in clips.json
  // Clips recomputed on the CPU reference and compared (evenly spread; kAllClips for all).
  std::uint64_t verify_clips = 0;
  // Caps the backend's chunk size (0: the backend's own limit). Tests use it to force chunking.
  std::uint64_t max_chunk_points = 0;
  // With IK: the first N clips also written as BVH (kAllClips for all), animating `skeleton`.
  std::uint64_t bvh_clips = 0;
  const Skeleton* skeleton = nullptr;
  std::vector<Actor> target_actors;  // root pose per target, for the BVH clips
  // The joints the IK does not move, per channel of `skeleton` (massreach/body_pose.hpp; empty:
  // the zero pose). The chain's base must follow it (follow_body_pose).
  std::vector<double> body_pose;
};

struct Difference {
  double max = 0.0;
  double mean = 0.0;
  std::uint64_t count = 0;
  void add(double d) {
    max = d > max ? d : max;
    mean += (d - mean) / static_cast<double>(++count);
  }
};

struct VerifyReport {
  std::uint64_t clips = 0;
  std::uint64_t points = 0;
  Difference hand;                   // metres, per coordinate
  Difference joints;                 // radians, per DOF (IK)
  Difference effector;               // metres, |FK(backend joints) - FK(reference joints)| (IK)
  std::uint64_t status_matches = 0;  // frames whose IK status agrees (IK)
};

struct RunSummary {
  std::uint64_t clips = 0;
  std::uint64_t points = 0;
  std::uint64_t chunks = 0;
  std::uint64_t flagged_clips = 0;
  double seconds = 0.0;
  std::uint64_t status_counts[4] = {0, 0, 0, 0};  // frames per IkStatus (IK)
  double max_joint_step = 0.0;  // radians, the largest DOF change between frames of a clip (IK)
  std::uint64_t bvh_written = 0;
  VerifyReport verify;
};

// Runs every clip of `plan` on `backend` and writes clips.json, hand.npy (and with IK joints.npy,
// ik_error.npy, ik_status.npy, bvh/). The directory appears whole or not at all: it is written
// beside the target as NAME.partial and swapped in at the end (host/io/result_dir.hpp). An
// existing directory is replaced only if it is empty or holds an earlier result. SIGINT/SIGTERM
// (install_interrupt_handlers) stop it between chunks with Interrupted, removing NAME.partial.
RunSummary run_job(const JobPlan& plan, Backend& backend, const RunOptions& options);

// The clip ranges run_job uses: consecutive clips, at most `max_points` output points each.
std::vector<ClipRange> plan_chunks(const RetargetPlan& plan, std::uint64_t max_points);

}  // namespace massreach
