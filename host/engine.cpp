#include "massreach/engine.hpp"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <memory>
#include <optional>
#include <string>
#include <system_error>

#include <nlohmann/json.hpp>

#include "io/clip_bvh.hpp"
#include "io/result_dir.hpp"
#include "massreach/error.hpp"
#include "massreach/interrupt.hpp"
#include "massreach/io.hpp"

namespace massreach {

namespace fs = std::filesystem;

std::vector<ClipRange> plan_chunks(const RetargetPlan& plan, std::uint64_t max_points) {
  std::vector<ClipRange> chunks;
  ClipRange current;
  std::uint64_t points = 0;
  for (std::uint64_t c = 0; c < plan.clip_count(); ++c) {
    const std::uint64_t frames = plan.clip_frames(c);
    if (frames > max_points) {
      throw Error("clip " + std::to_string(c) + " has " + std::to_string(frames) +
                  " frames, more than one chunk holds (" + std::to_string(max_points) + ")");
    }
    if (points + frames > max_points) {
      chunks.push_back(current);
      current = ClipRange{c, 0};
      points = 0;
    }
    ++current.count;
    points += frames;
  }
  if (current.count > 0) chunks.push_back(current);
  return chunks;
}

namespace {

// clips.json is streamed one clip at a time: a job of millions of clips never holds them all.
class ClipsJsonWriter {
 public:
  ClipsJsonWriter(const fs::path& path, const nlohmann::json& job) : path_(path) {
    file_ = std::fopen(path.string().c_str(), "wb");
    if (file_ == nullptr) throw Error(path.string() + ": cannot open for writing");
    std::fprintf(file_, "{\"format\": \"massreach.clips/1\",\n\"job\": %s,\n\"clips\": [\n",
                 job.dump().c_str());
  }
  ~ClipsJsonWriter() {
    if (file_ != nullptr) std::fclose(file_);
  }
  ClipsJsonWriter(const ClipsJsonWriter&) = delete;
  ClipsJsonWriter& operator=(const ClipsJsonWriter&) = delete;

  void add(const nlohmann::json& clip) {
    std::fprintf(file_, "%s%s", first_ ? "" : ",\n", clip.dump().c_str());
    first_ = false;
  }

  void finish() {
    std::fprintf(file_, "\n]}\n");
    const bool failed = std::ferror(file_) != 0;
    const bool close_failed = std::fclose(file_) != 0;
    file_ = nullptr;
    if (failed || close_failed) throw Error(path_.string() + ": write failed");
  }

 private:
  fs::path path_;
  std::FILE* file_ = nullptr;
  bool first_ = true;
};

nlohmann::json job_description(const JobPlan& plan, const Backend& backend,
                               const RunOptions& options) {
  const RetargetPlan& rp = plan.retarget;
  nlohmann::json job = {
      {"frame", to_string(rp.options.frame)},
      {"axis", to_string(rp.options.axis)},
      {"scale", rp.options.scale},
      {"backend", backend.name()},
      {"device", backend.device_name()},
      {"demos_file", options.demos_file},
      {"targets_file", options.targets_file},
      {"demo_count", rp.demo_count()},
      {"target_count", rp.target_count},
      {"clip_count", rp.clip_count()},
      {"point_count", rp.point_count()},
      {"clip_index", "demo * target_count + target"},
  };
  nlohmann::json files = {{"hand", "hand.npy"}};
  if (plan.ik) {
    nlohmann::json dofs = nlohmann::json::array();
    for (const ChainDof& dof : plan.ik->chain.dofs) dofs.push_back(dof.name);
    job["dofs"] = dofs;
    job["ik_status_codes"] = {"converged", "iteration-cap", "unreachable", "limit-bound"};
    files["joints"] = "joints.npy";
    files["ik_error"] = "ik_error.npy";
    files["ik_status"] = "ik_status.npy";
  }
  job["files"] = files;
  return job;
}

// Which clips the reference recomputes: `wanted` of them, spread evenly over the job.
bool is_verified(std::uint64_t clip, std::uint64_t clip_count, std::uint64_t wanted) {
  if (wanted == 0) return false;
  if (wanted >= clip_count) return true;
  return clip % (clip_count / wanted) == 0 && clip / (clip_count / wanted) < wanted;
}

// Compares one clip of the backend's chunk with the reference computed afresh in double.
void verify_clip(const JobPlan& plan, std::uint64_t clip, const ChunkResult& result,
                 std::uint64_t at, IkWorkspace& ws, VerifyReport& r) {
  ClipReference ref;
  reference_clip(plan, clip, ws, ref);
  for (std::size_t f = 0; f < ref.hand.size(); ++f) {
    for (int k = 0; k < 3; ++k) {
      r.hand.add(std::abs(static_cast<double>(result.hand[(at + f) * 3 + k]) - ref.hand[f][k]));
    }
  }
  ++r.clips;
  r.points += ref.hand.size();
  if (!plan.ik) return;
  const ChainModel& chain = plan.ik->chain;
  const std::size_t dofs = chain.dofs.size();
  const glm::dmat4& base = plan.ik->target_base[plan.retarget.target_of(clip)];
  std::vector<double> q(dofs);
  for (std::size_t f = 0; f < ref.hand.size(); ++f) {
    for (std::size_t k = 0; k < dofs; ++k) {
      q[k] = result.joints[(at + f) * dofs + k];
      r.joints.add(std::abs(q[k] - ref.joints[f * dofs + k]));
    }
    const std::span<const double> ref_q(ref.joints.data() + f * dofs, dofs);
    r.effector.add(
        glm::length(effector_position(chain, base, q) - effector_position(chain, base, ref_q)));
    if (result.ik_status[at + f] == static_cast<std::uint8_t>(ref.ik_status[f])) {
      ++r.status_matches;
    }
  }
}

// One clip's entry in clips.json (its rows start at `at` in the chunk's result); counts its flags
// and, with IK, its frames' statuses into `summary`.
nlohmann::json clip_entry(const JobPlan& plan, std::uint64_t clip, const ChunkResult& result,
                          std::uint64_t at, RunSummary& summary) {
  const RetargetPlan& rp = plan.retarget;
  const std::uint32_t flags = rp.clip_flags(clip);
  if (flags != kFrameOk) ++summary.flagged_clips;
  nlohmann::json entry = {{"index", clip},
                          {"demo", rp.demo_of(clip)},
                          {"demo_name", rp.demo_names[rp.demo_of(clip)]},
                          {"target", rp.target_of(clip)},
                          {"frame_offset", rp.clip_first_point(clip)},
                          {"frame_count", rp.clip_frames(clip)},
                          {"frame_time", rp.demo_frame_time[rp.demo_of(clip)]},
                          {"flags", frame_flag_names(flags)}};
  if (!plan.ik) return entry;
  std::uint64_t counts[4] = {0, 0, 0, 0};
  float max_error = 0.0f;
  float max_joint_step = 0.0f;  // radians, between consecutive frames
  const std::size_t dofs = plan.ik->chain.dofs.size();
  for (std::uint64_t f = at; f < at + rp.clip_frames(clip); ++f) {
    ++counts[result.ik_status[f] & 3u];
    max_error = std::max(max_error, result.ik_error[f]);
    for (std::size_t k = 0; f > at && k < dofs; ++k) {
      max_joint_step = std::max(max_joint_step, std::abs(result.joints[f * dofs + k] -
                                                         result.joints[(f - 1) * dofs + k]));
    }
  }
  for (int k = 0; k < 4; ++k) summary.status_counts[k] += counts[k];
  summary.max_joint_step = std::max(summary.max_joint_step, double(max_joint_step));
  entry["ik"] = {{"max_error", max_error},   {"max_joint_step", max_joint_step},
                 {"converged", counts[0]},   {"iteration_cap", counts[1]},
                 {"unreachable", counts[2]}, {"limit_bound", counts[3]}};
  return entry;
}

}  // namespace

RunSummary run_job(const JobPlan& plan, Backend& backend, const RunOptions& options) {
  const auto start = std::chrono::steady_clock::now();
  const RetargetPlan& rp = plan.retarget;
  ResultDirectory dir(options.out_dir);
  const std::uint64_t points = rp.point_count();
  const std::uint64_t dofs = plan.ik ? plan.ik->chain.dofs.size() : 0;

  NpyWriter hand(dir.path("hand.npy"), NpyType::Float32, {points, 3});
  std::optional<NpyWriter> joints, ik_error, ik_status;
  if (plan.ik) {
    joints.emplace(dir.path("joints.npy"), NpyType::Float32,
                   std::vector<std::uint64_t>{points, dofs});
    ik_error.emplace(dir.path("ik_error.npy"), NpyType::Float32,
                     std::vector<std::uint64_t>{points});
    ik_status.emplace(dir.path("ik_status.npy"), NpyType::UInt8,
                      std::vector<std::uint64_t>{points});
  }
  ClipsJsonWriter clips(dir.path("clips.json"), job_description(plan, backend, options));
  if (plan.ik && options.skeleton != nullptr && options.bvh_clips > 0) {
    fs::create_directories(dir.path("bvh"));
  }

  std::uint64_t max_points = backend.max_chunk_points(plan);
  if (options.max_chunk_points != 0) max_points = std::min(max_points, options.max_chunk_points);

  IkWorkspace ws;
  RunSummary summary;
  summary.clips = rp.clip_count();
  summary.points = points;
  for (const ClipRange& range : plan_chunks(rp, max_points)) {
    throw_if_interrupted();
    const ChunkResult result = backend.run(plan, range);
    hand.write(result.hand);
    if (plan.ik) {
      joints->write(result.joints);
      ik_error->write(result.ik_error);
      ik_status->write(result.ik_status);
    }
    const std::uint64_t chunk_first = rp.clip_first_point(range.first);
    for (std::uint64_t c = range.first; c < range.first + range.count; ++c) {
      const std::uint64_t first = rp.clip_first_point(c);
      nlohmann::json entry = clip_entry(plan, c, result, first - chunk_first, summary);
      if (plan.ik && options.skeleton != nullptr && c < options.bvh_clips) {
        const std::string name = "clip_" + std::to_string(c) + ".bvh";
        const Actor actor =
            options.target_actors.empty() ? Actor{} : options.target_actors[rp.target_of(c)];
        write_clip_bvh(
            dir.path("bvh") / name, *options.skeleton, plan.ik->chain, actor,
            result.joints.subspan((first - chunk_first) * dofs, rp.clip_frames(c) * dofs),
            rp.demo_frame_time[rp.demo_of(c)], options.body_pose);
        entry["bvh"] = "bvh/" + name;
        ++summary.bvh_written;
      }
      clips.add(entry);
      if (is_verified(c, rp.clip_count(), options.verify_clips)) {
        verify_clip(plan, c, result, first - chunk_first, ws, summary.verify);
      }
    }
    ++summary.chunks;
  }
  hand.finish();
  if (plan.ik) {
    joints->finish();
    ik_error->finish();
    ik_status->finish();
  }
  clips.finish();
  dir.commit();
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return summary;
}

}  // namespace massreach
