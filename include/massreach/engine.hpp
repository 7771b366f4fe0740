#pragma once
// Runs a prepared job chunk by chunk on a backend and writes the result directory (DESIGN.md s.4).
#include <cstdint>
#include <filesystem>
#include <functional>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "massreach/backend.hpp"
#include "massreach/skeleton.hpp"

namespace massreach {

inline constexpr std::uint64_t kAllClips = std::numeric_limits<std::uint64_t>::max();

class ReferenceCheck;

// "hand,joints,ik_error,ik_status" (any non-empty subset, any order). Throws InputError naming
// --outputs for unknown or repeated names, and for IK outputs when the job has no IK.
OutputSelection parse_outputs(const std::string& list, bool ik);
// Everything that applies: hand, and with IK the three IK arrays.
OutputSelection default_outputs(bool ik);

// The I-th of N disjoint slices of the clip index space (index in [0, count)).
struct Shard {
  std::uint64_t index = 0;
  std::uint64_t count = 1;
};
inline constexpr std::uint64_t kMaxShards = 1000000;
// "I/N" with 0 <= I < N <= kMaxShards; throws InputError naming --shard otherwise.
Shard parse_shard(const std::string& text);
// The clips of `shard`: consecutive, in the whole job's numbering, as even as integers allow.
ClipRange shard_clips(std::uint64_t clip_count, Shard shard);

// How far a job is, reported after each chunk is written.
struct ProgressUpdate {
  std::uint64_t clips_done = 0;
  std::uint64_t clips_total = 0;
  std::uint64_t points_done = 0;
  double seconds = 0.0;  // since run_job started
};

struct RunOptions {
  std::filesystem::path out_dir;
  // How the job was made, recorded in clips.json so that `massreach verify DIR` can make it again.
  const JobSpec* spec = nullptr;
  // With it, every chunk is also checked (include/massreach/verify.hpp).
  ReferenceCheck* verify = nullptr;
  // Caps the backend's chunk size (0: the backend's own limit). Tests use it to force chunking.
  std::uint64_t max_chunk_points = 0;
  // With IK: the first N clips also written as BVH (kAllClips for all), animating `skeleton`.
  std::uint64_t bvh_clips = 0;
  const Skeleton* skeleton = nullptr;
  std::vector<Actor> target_actors;  // root pose per target, for the BVH clips
  // The joints the IK does not move, per channel of `skeleton` (massreach/body_pose.hpp; empty:
  // the zero pose). The chain's base must follow it (follow_body_pose).
  std::vector<double> body_pose;
  std::optional<OutputSelection> outputs;  // unset: default_outputs(plan has IK)
  std::optional<Shard> shard;              // unset: the whole job (clips.json then has no "shard")
  // Called after each chunk is written (from the writing thread); empty: no progress.
  std::function<void(const ProgressUpdate&)> progress;
};
// The arrays a run of `plan` with `options` writes: options.outputs, or the default.
OutputSelection written_outputs(const JobPlan& plan, const RunOptions& options);

struct RunSummary {
  std::uint64_t clips = 0;
  std::uint64_t points = 0;
  std::uint64_t chunks = 0;
  std::uint64_t flagged_clips = 0;
  double seconds = 0.0;
  std::uint64_t status_counts[4] = {0, 0, 0, 0};  // frames per IkStatus (IK)
  double max_joint_step = 0.0;  // radians, the largest DOF change between frames of a clip (IK)
  // radians, orientation-aware IK: the largest and the sum of the frames' orientation errors
  double max_orientation_error = 0.0;
  double sum_orientation_error = 0.0;
  std::uint64_t bvh_written = 0;
};

// Runs the clips of `plan` (those of options.shard) on `backend` and writes the result directory
// (README "Results"): clips.json (the job, the demo and target tables), the selected per-frame
// arrays, the per-clip columns, bvh/. Chunk k+1 is computed while chunk k is written, each .npy
// written incrementally, so memory stays bounded whatever the job size. The directory appears
// whole or not at all: it is written beside the target as NAME.partial and swapped in at the end
// (host/io/result_dir.hpp). An existing directory is replaced only if it is empty or holds an
// earlier result. SIGINT/SIGTERM (install_interrupt_handlers) stop it between chunks with
// Interrupted, removing NAME.partial.
RunSummary run_job(const JobPlan& plan, Backend& backend, const RunOptions& options);

// The clip ranges run_job uses: consecutive clips of `clips`, at most `max_points` output points
// each.
std::vector<ClipRange> plan_chunks(const RetargetPlan& plan, std::uint64_t max_points,
                                   ClipRange clips);
std::vector<ClipRange> plan_chunks(const RetargetPlan& plan, std::uint64_t max_points);
// The chunks run_job runs `options`' clips in: within the backend's and the options' limits, and
// at least 16 of them where chunks of 65,536 points allow (so writing overlaps computing).
std::vector<ClipRange> job_chunks(const JobPlan& plan, const Backend& backend,
                                  const RunOptions& options);

// Joins the results of the N shards of one job (run_job with --shard I/N) into `out_dir`, file
// for file and byte for byte the result of the unsharded run. Throws InputError naming the shard
// directory for shards of different jobs, missing or duplicated shards. Returns the clip count.
std::uint64_t merge_shards(const std::filesystem::path& out_dir,
                           const std::vector<std::filesystem::path>& shard_dirs);

}  // namespace massreach
