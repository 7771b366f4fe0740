#include "massreach/engine.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <future>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <system_error>
#include <type_traits>

#include <nlohmann/json.hpp>

#include "io/clip_bvh.hpp"
#include "io/job_json.hpp"
#include "io/json_fields.hpp"
#include "io/result_dir.hpp"
#include "massreach/error.hpp"
#include "massreach/interrupt.hpp"
#include "massreach/io.hpp"
#include "massreach/verify.hpp"
#include "model/joint_step.hpp"

namespace massreach {

namespace fs = std::filesystem;

namespace {
constexpr std::uint64_t kMinChunks = 16;
constexpr std::uint64_t kMinChunkPoints = 1 << 16;
}  // namespace

std::vector<ClipRange> plan_chunks(const RetargetPlan& plan, std::uint64_t max_points,
                                   ClipRange clips) {
  std::vector<ClipRange> chunks;
  ClipRange current{clips.first, 0};
  std::uint64_t points = 0;
  for (std::uint64_t c = clips.first; c < clips.first + clips.count; ++c) {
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

std::vector<ClipRange> plan_chunks(const RetargetPlan& plan, std::uint64_t max_points) {
  return plan_chunks(plan, max_points, ClipRange{0, plan.clip_count()});
}

OutputSelection default_outputs(bool ik) {
  return OutputSelection{true, ik, ik, ik};
}

OutputSelection written_outputs(const JobPlan& plan, const RunOptions& options) {
  return options.outputs.value_or(default_outputs(plan.ik.has_value()));
}

OutputSelection parse_outputs(const std::string& list, bool ik) {
  OutputSelection selected{false, false, false, false, false};
  std::size_t begin = 0;
  while (begin <= list.size()) {
    const std::size_t comma = std::min(list.find(',', begin), list.size());
    const std::string name = list.substr(begin, comma - begin);
    bool* flag = name == "hand"                   ? &selected.hand
                 : name == "joints"               ? &selected.joints
                 : name == "ik_error"             ? &selected.ik_error
                 : name == "ik_status"            ? &selected.ik_status
                 : name == "ik_orientation_error" ? &selected.ik_orientation_error
                                                  : nullptr;
    if (flag == nullptr) {
      throw InputError("--outputs", list,
                       "unknown output '" + name +
                           "' (expected hand, joints, ik_error, ik_status, ik_orientation_error)");
    }
    if (*flag) throw InputError("--outputs", list, "'" + name + "' given twice");
    if (!ik && flag != &selected.hand) {
      throw InputError("--outputs", list, "'" + name + "' needs --ik");
    }
    *flag = true;
    begin = comma + 1;
  }
  return selected;
}

Shard parse_shard(const std::string& text) {
  const auto slash = text.find('/');
  const auto digits = [](const std::string& s) {
    return !s.empty() && s.size() < 8 && s.find_first_not_of("0123456789") == std::string::npos;
  };
  if (slash != std::string::npos && digits(text.substr(0, slash)) &&
      digits(text.substr(slash + 1))) {
    const Shard shard{std::stoull(text.substr(0, slash)), std::stoull(text.substr(slash + 1))};
    if (shard.count > 0 && shard.count <= kMaxShards && shard.index < shard.count) return shard;
  }
  throw InputError("--shard", text, "expected I/N with 0 <= I < N <= 1000000 (e.g. 0/4)");
}

ClipRange shard_clips(std::uint64_t clip_count, Shard shard) {
  // clip_count * index / count without overflowing (count <= kMaxShards).
  const auto boundary = [&](std::uint64_t i) {
    return clip_count / shard.count * i + clip_count % shard.count * i / shard.count;
  };
  const std::uint64_t first = boundary(shard.index);
  return ClipRange{first, boundary(shard.index + 1) - first};
}

namespace {

// clips.json: one top-level key per line, arrays one element per line, keys in nlohmann's
// (sorted) order. merge_shards() writes the merged result through this same function, so a
// merged clips.json is byte for byte the unsharded one.
void write_clips_json(const fs::path& path, const nlohmann::json& doc) {
  std::string text = "{";
  bool first_key = true;
  for (const auto& [key, value] : doc.items()) {
    text += first_key ? "\n" : ",\n";
    first_key = false;
    text += nlohmann::json(key).dump();
    text += ": ";
    if (value.is_array()) {
      text += "[";
      for (std::size_t i = 0; i < value.size(); ++i) {
        text += i == 0 ? "\n" : ",\n";
        text += value[i].dump();
      }
      text += "\n]";
    } else {
      text += value.dump();
    }
  }
  text += "\n}\n";
  write_whole_file(path, text);
}

// FNV-1a over the plan's numbers: shards of one job agree on it, shards of jobs that differ in
// any input (not only in file names) do not.
class Fingerprint {
 public:
  template <typename T>
  void add(const T& value) {
    static_assert(std::is_trivially_copyable_v<T>);
    const auto* bytes = reinterpret_cast<const unsigned char*>(&value);
    for (std::size_t i = 0; i < sizeof(T); ++i) hash_ = (hash_ ^ bytes[i]) * 0x100000001b3ull;
  }
  template <typename T>
  void add_all(const std::vector<T>& values) {
    add(values.size());
    for (const T& v : values) add(v);
  }
  void add(const std::string& text) {
    add(text.size());
    for (const char ch : text) add(ch);
  }
  std::string hex() const {
    char out[17];
    std::snprintf(out, sizeof out, "%016llx", static_cast<unsigned long long>(hash_));
    return out;
  }

 private:
  std::uint64_t hash_ = 0xcbf29ce484222325ull;
};

std::string plan_fingerprint(const JobPlan& plan) {
  const RetargetPlan& rp = plan.retarget;
  Fingerprint f;
  // Field by field: struct padding holds arbitrary bytes.
  f.add(static_cast<int>(rp.options.frame));
  f.add(static_cast<int>(rp.options.axis));
  f.add(rp.options.scale);
  f.add(rp.target_count);
  f.add_all(rp.local_points);
  f.add_all(rp.demo_first_point);
  f.add_all(rp.demo_flags);
  f.add_all(rp.demo_frame_time);
  f.add(rp.demo_names.size());
  for (const std::string& name : rp.demo_names) f.add(name);
  for (const Frame& frame : rp.target_frames) {
    f.add(frame.origin);
    f.add(frame.basis);
    f.add(frame.scale);
    f.add(frame.flags);
  }
  if (plan.ik) {
    for (const ChainDof& dof : plan.ik->chain.dofs) {
      f.add(dof.name);
      f.add(dof.offset);
      f.add(dof.axis);
      f.add(dof.lower);
      f.add(dof.upper);
      f.add(dof.rest);
    }
    f.add(plan.ik->chain.effector_offset);
    const IkSettings& settings = plan.ik->settings;
    f.add(settings.max_iterations);
    f.add(settings.tolerance);
    f.add(settings.null_space_gain);
    f.add(settings.max_step);
    // Only jobs with repairs: the fingerprints of those without stay as they were.
    if (settings.repairs > 0) f.add(settings.repairs);
    f.add_all(plan.ik->target_base);
    // Only orientation-aware jobs: position-only fingerprints stay as they were.
    if (settings.orientation_weight > 0.0) {
      f.add(settings.orientation_weight);
      f.add(settings.orientation_tolerance);
      f.add_all(rp.local_orientations);
    }
  }
  return f.hex();
}

// The per-clip columns (README "Results"), one .npy each, named by their key in job.clip_columns.
struct ClipColumnFiles {
  static constexpr const char* kFrameOffset = "clip_frame_offset.npy";
  static constexpr const char* kFlags = "clip_flags.npy";
  static constexpr const char* kStatusCounts = "clip_ik_status_counts.npy";
  static constexpr const char* kMaxError = "clip_ik_max_error.npy";
  static constexpr const char* kMaxJointStep = "clip_max_joint_step.npy";
  static constexpr const char* kMaxOrientationError = "clip_ik_max_orientation_error.npy";
};

// The job solves for the hand's orientation too (IkSettings::orientation_weight).
bool oriented(const JobPlan& plan) {
  return plan.ik && plan.ik->settings.orientation_weight > 0.0;
}

nlohmann::json job_description(const JobPlan& plan, const Backend& backend,
                               const RunOptions& options) {
  const RetargetPlan& rp = plan.retarget;
  nlohmann::json job = {
      {"frame", to_string(rp.options.frame)},
      {"axis", to_string(rp.options.axis)},
      {"scale", rp.options.scale},
      {"backend", backend.name()},
      {"device", backend.device_name()},
      {"demo_count", rp.demo_count()},
      {"target_count", rp.target_count},
      {"clip_count", rp.clip_count()},
      {"point_count", rp.point_count()},
      {"clip_index", "demo * target_count + target"},
      {"fingerprint", plan_fingerprint(plan)},
  };
  const OutputSelection outputs = written_outputs(plan, options);
  nlohmann::json files = nlohmann::json::object();
  if (outputs.hand) files["hand"] = "hand.npy";
  nlohmann::json columns = {{"frame_offset", ClipColumnFiles::kFrameOffset},
                            {"flags", ClipColumnFiles::kFlags}};
  if (plan.ik) {
    nlohmann::json dofs = nlohmann::json::array();
    for (const ChainDof& dof : plan.ik->chain.dofs) dofs.push_back(dof.name);
    job["dofs"] = dofs;
    job["ik_status_codes"] = {"converged", "iteration-cap", "unreachable", "limit-bound"};
    if (outputs.joints) files["joints"] = "joints.npy";
    if (outputs.ik_error) files["ik_error"] = "ik_error.npy";
    if (outputs.ik_status) files["ik_status"] = "ik_status.npy";
    if (oriented(plan) && outputs.ik_orientation_error) {
      files["ik_orientation_error"] = "ik_orientation_error.npy";
    }
    if (oriented(plan)) columns["ik_max_orientation_error"] = ClipColumnFiles::kMaxOrientationError;
    columns["ik_status_counts"] = ClipColumnFiles::kStatusCounts;
    columns["ik_max_error"] = ClipColumnFiles::kMaxError;
    columns["max_joint_step"] = ClipColumnFiles::kMaxJointStep;
    if (options.skeleton != nullptr && options.bvh_clips > 0) {
      job["bvh"] = {{"clips", std::min(options.bvh_clips, rp.clip_count())},
                    {"path", "bvh/clip_{index}.bvh"}};
    }
  }
  job["files"] = files;
  job["clip_columns"] = columns;
  if (options.spec != nullptr) {
    std::string chain;
    if (plan.ik && options.skeleton != nullptr) {
      chain = options.skeleton->joints[plan.ik->chain.base_joint].name + ":" +
              options.skeleton->joints[plan.ik->chain.effector_joint].name;
    }
    record_job_spec(*options.spec, chain, job);
  }
  return job;
}

// The small tables of clips.json: per demo and per target, what the per-clip columns refer to.
nlohmann::json demo_table(const RetargetPlan& rp) {
  nlohmann::json demos = nlohmann::json::array();
  for (std::uint64_t d = 0; d < rp.demo_count(); ++d) {
    demos.push_back({{"name", rp.demo_names[d]},
                     {"frame_count", rp.demo_first_point[d + 1] - rp.demo_first_point[d]},
                     {"frame_time", rp.demo_frame_time[d]},
                     {"flags", frame_flag_names(rp.demo_flags[d])}});
  }
  return demos;
}

nlohmann::json target_table(const RetargetPlan& rp) {
  nlohmann::json targets = nlohmann::json::array();
  for (const Frame& frame : rp.target_frames) {
    targets.push_back({{"object", {frame.origin.x, frame.origin.y, frame.origin.z}},
                       {"flags", frame_flag_names(frame.flags)}});
  }
  return targets;
}

// Writes a job's result chunk by chunk into a staged directory: the selected per-frame arrays, the
// per-clip columns, BVH clips, and at finish() clips.json. add() runs on the writing thread.
class ResultWriter {
 public:
  ResultWriter(const ResultDirectory& dir, const JobPlan& plan, const Backend& backend,
               const RunOptions& options, ClipRange clips)
      : dir_(dir),
        plan_(plan),
        options_(options),
        outputs_(written_outputs(plan, options)),
        clips_(clips),
        dofs_(plan.ik ? plan.ik->chain.dofs.size() : 0),
        doc_({{"format", "massreach.clips/2"},
              {"job", job_description(plan, backend, options)},
              {"demos", demo_table(plan.retarget)},
              {"targets", target_table(plan.retarget)}}) {
    const RetargetPlan& rp = plan.retarget;
    const std::uint64_t first_point = clips.count > 0 ? rp.clip_first_point(clips.first) : 0;
    const std::uint64_t end_point = clips.count > 0
                                        ? rp.clip_first_point(clips.first + clips.count - 1) +
                                              rp.clip_frames(clips.first + clips.count - 1)
                                        : 0;
    points_ = end_point - first_point;
    if (options.shard) {
      doc_["shard"] = {{"index", options.shard->index}, {"count", options.shard->count},
                       {"first_clip", clips.first},     {"clip_count", clips.count},
                       {"first_point", first_point},    {"point_count", points_}};
    }
    const auto array = [&](const char* name, NpyType type, std::vector<std::uint64_t> shape) {
      return std::make_unique<NpyWriter>(dir.path(name), type, std::move(shape));
    };
    if (outputs_.hand) hand_ = array("hand.npy", NpyType::Float32, {points_, 3});
    if (plan.ik && outputs_.joints)
      joints_ = array("joints.npy", NpyType::Float32, {points_, dofs_});
    if (plan.ik && outputs_.ik_error)
      ik_error_ = array("ik_error.npy", NpyType::Float32, {points_});
    if (plan.ik && outputs_.ik_status)
      ik_status_ = array("ik_status.npy", NpyType::UInt8, {points_});
    if (oriented(plan) && outputs_.ik_orientation_error) {
      ik_orientation_error_ = array("ik_orientation_error.npy", NpyType::Float32, {points_});
    }
    if (oriented(plan)) {
      max_orientation_error_ =
          array(ClipColumnFiles::kMaxOrientationError, NpyType::Float32, {clips.count});
    }
    frame_offset_ = array(ClipColumnFiles::kFrameOffset, NpyType::UInt64, {clips.count});
    flags_ = array(ClipColumnFiles::kFlags, NpyType::UInt8, {clips.count});
    if (plan.ik) {
      status_counts_ = array(ClipColumnFiles::kStatusCounts, NpyType::UInt32, {clips.count, 4});
      max_error_ = array(ClipColumnFiles::kMaxError, NpyType::Float32, {clips.count});
      max_joint_step_ = array(ClipColumnFiles::kMaxJointStep, NpyType::Float32, {clips.count});
      if (options.skeleton != nullptr && options.bvh_clips > 0 && clips.first < options.bvh_clips &&
          clips.count > 0) {
        fs::create_directories(dir.path("bvh"));
      }
    }
  }

  std::uint64_t points() const { return points_; }

  // One chunk's rows, in clip order after the previous chunk's.
  void add(ClipRange range, const ChunkResult& result, RunSummary& summary) {
    if (hand_) hand_->write(result.hand);
    if (joints_) joints_->write(result.joints);
    if (ik_error_) ik_error_->write(result.ik_error);
    if (ik_status_) ik_status_->write(result.ik_status);
    if (ik_orientation_error_) ik_orientation_error_->write(result.ik_orientation_error);
    add_clip_columns(range, result, summary);
    if (options_.verify != nullptr) options_.verify->check_chunk(range, result);
    const RetargetPlan& rp = plan_.retarget;
    const std::uint64_t chunk_first = rp.clip_first_point(range.first);
    for (std::uint64_t c = range.first; c < range.first + range.count; ++c) {
      const std::uint64_t at = rp.clip_first_point(c) - chunk_first;
      if (plan_.ik && options_.skeleton != nullptr && c < options_.bvh_clips) {
        const Actor actor =
            options_.target_actors.empty() ? Actor{} : options_.target_actors[rp.target_of(c)];
        std::string name = "clip_";
        name += std::to_string(c);
        name += ".bvh";
        write_clip_bvh(dir_.path("bvh") / name, *options_.skeleton, plan_.ik->chain, actor,
                       result.joints.subspan(at * dofs_, rp.clip_frames(c) * dofs_),
                       rp.demo_frame_time[rp.demo_of(c)], options_.body_pose);
        ++summary.bvh_written;
      }
    }
  }

  void finish() {
    for (auto* array :
         {&hand_, &joints_, &ik_error_, &ik_status_, &ik_orientation_error_, &frame_offset_,
          &flags_, &status_counts_, &max_error_, &max_joint_step_, &max_orientation_error_}) {
      if (*array) (*array)->finish();
    }
    write_clips_json(dir_.path("clips.json"), doc_);
  }

 private:
  // Per clip: its first row, its flags, and with IK its status counts, largest error and largest
  // joint step between consecutive frames. Counts the flagged clips and frame statuses.
  void add_clip_columns(ClipRange range, const ChunkResult& result, RunSummary& summary) {
    const RetargetPlan& rp = plan_.retarget;
    std::vector<std::uint64_t> offsets(range.count);
    std::vector<std::uint8_t> flags(range.count);
    std::vector<std::uint32_t> counts(plan_.ik ? range.count * 4 : 0);
    std::vector<float> max_error(plan_.ik ? range.count : 0);
    std::vector<float> max_step(plan_.ik ? range.count : 0);
    std::vector<float> max_orientation(oriented(plan_) ? range.count : 0);
    const std::uint64_t chunk_first = rp.clip_first_point(range.first);
    for (std::uint64_t k = 0; k < range.count; ++k) {
      const std::uint64_t c = range.first + k;
      offsets[k] = rp.clip_first_point(c);
      flags[k] = static_cast<std::uint8_t>(rp.clip_flags(c));
      if (flags[k] != kFrameOk) ++summary.flagged_clips;
      if (!plan_.ik) continue;
      const std::uint64_t at = offsets[k] - chunk_first;
      const std::uint64_t frames = rp.clip_frames(c);
      for (std::uint64_t f = at; f < at + frames; ++f) {
        ++counts[k * 4 + (result.ik_status[f] & 3u)];
        max_error[k] = std::max(max_error[k], result.ik_error[f]);
        if (!max_orientation.empty()) {
          max_orientation[k] = std::max(max_orientation[k], result.ik_orientation_error[f]);
          summary.sum_orientation_error += result.ik_orientation_error[f];
        }
      }
      max_step[k] = max_joint_step(result.joints.subspan(at * dofs_, frames * dofs_), dofs_);
      for (int s = 0; s < 4; ++s) summary.status_counts[s] += counts[k * 4 + s];
      summary.max_joint_step = std::max(summary.max_joint_step, double(max_step[k]));
      if (!max_orientation.empty()) {
        summary.max_orientation_error =
            std::max(summary.max_orientation_error, double(max_orientation[k]));
      }
    }
    frame_offset_->write(offsets);
    flags_->write(flags);
    if (!plan_.ik) return;
    status_counts_->write(counts);
    max_error_->write(max_error);
    max_joint_step_->write(max_step);
    if (max_orientation_error_) max_orientation_error_->write(max_orientation);
  }

  const ResultDirectory& dir_;
  const JobPlan& plan_;
  const RunOptions& options_;
  OutputSelection outputs_;
  ClipRange clips_;
  std::uint64_t dofs_ = 0;
  std::uint64_t points_ = 0;
  nlohmann::json doc_;
  std::unique_ptr<NpyWriter> hand_, joints_, ik_error_, ik_status_, ik_orientation_error_;
  std::unique_ptr<NpyWriter> frame_offset_, flags_, status_counts_, max_error_, max_joint_step_,
      max_orientation_error_;
};

}  // namespace

std::vector<ClipRange> job_chunks(const JobPlan& plan, const Backend& backend,
                                  const RunOptions& options) {
  const RetargetPlan& rp = plan.retarget;
  const ClipRange clips = shard_clips(rp.clip_count(), options.shard.value_or(Shard{}));
  std::uint64_t max_points = backend.max_chunk_points(plan);
  if (options.max_chunk_points != 0) max_points = std::min(max_points, options.max_chunk_points);
  // Enough chunks for writing to overlap computing and for progress to move, none so small that
  // per-chunk costs show (the results do not depend on the chunking).
  std::uint64_t longest_clip = 0;
  for (std::uint64_t d = 0; d < rp.demo_count(); ++d) {
    longest_clip = std::max(longest_clip, rp.demo_first_point[d + 1] - rp.demo_first_point[d]);
  }
  const std::uint64_t points = clips.count == 0
                                   ? 0
                                   : rp.clip_first_point(clips.first + clips.count - 1) +
                                         rp.clip_frames(clips.first + clips.count - 1) -
                                         rp.clip_first_point(clips.first);
  max_points = std::min(max_points, std::max({points / kMinChunks, kMinChunkPoints, longest_clip}));
  return plan_chunks(rp, max_points, clips);
}

RunSummary run_job(const JobPlan& plan, Backend& backend, const RunOptions& options) {
  const auto start = std::chrono::steady_clock::now();
  const RetargetPlan& rp = plan.retarget;
  const ClipRange clips = shard_clips(rp.clip_count(), options.shard.value_or(Shard{}));
  ResultDirectory dir(options.out_dir);
  ResultWriter writer(dir, plan, backend, options, clips);

  RunSummary summary;
  summary.clips = clips.count;
  summary.points = writer.points();
  ProgressUpdate progress{0, clips.count, 0, 0.0};
  // What the chunks must hold: the arrays written, and the hand the reference check compares.
  OutputSelection computed = written_outputs(plan, options);
  computed.hand = computed.hand || options.verify != nullptr;
  // Chunk k is written on another thread while chunk k+1 is computed here: the backend keeps the
  // views of one run() valid through the next (backend.hpp).
  std::future<void> writing;
  for (const ClipRange& range : job_chunks(plan, backend, options)) {
    throw_if_interrupted();
    const ChunkResult result = backend.run(plan, range, computed);
    if (writing.valid()) writing.get();
    writing = std::async(std::launch::async, [&, range, result] {
      writer.add(range, result, summary);
      progress.clips_done += range.count;
      progress.points_done += rp.clip_first_point(range.first + range.count - 1) +
                              rp.clip_frames(range.first + range.count - 1) -
                              rp.clip_first_point(range.first);
      progress.seconds =
          std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      if (options.progress) options.progress(progress);
    });
    ++summary.chunks;
  }
  if (writing.valid()) writing.get();
  writer.finish();
  dir.commit();
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return summary;
}

namespace {

struct ShardResult {
  fs::path dir;
  nlohmann::json doc;  // clips.json without "shard"
  std::uint64_t index = 0;
  std::uint64_t count = 0;
  std::uint64_t clip_count = 0;
  std::uint64_t point_count = 0;
};

ShardResult read_shard(const fs::path& dir) {
  const fs::path file = dir / "clips.json";
  if (!fs::exists(file)) {
    throw InputError(dir.string(), "directory", "no clips.json: not a massreach shard result");
  }
  ShardResult shard{dir, read_clips_document(file)};
  const json_fields::Context ctx{file.string(), ""};
  const nlohmann::json* info = json_fields::optional(shard.doc, "shard", ctx);
  if (info == nullptr) {
    throw InputError(file.string(), "shard", "missing: a result run without --shard I/N");
  }
  const json_fields::Context at = ctx.field("shard");
  const auto count = [&](const char* key) {
    const nlohmann::json& v = json_fields::require(*info, key, at);
    if (!v.is_number_unsigned()) at.field(key).fail("expected a non-negative integer");
    return v.get<std::uint64_t>();
  };
  shard.index = count("index");
  shard.count = count("count");
  shard.clip_count = count("clip_count");
  shard.point_count = count("point_count");
  shard.doc.erase("shard");
  return shard;
}

// The first top-level or job field in which two results differ, for the error message.
std::string first_difference(const nlohmann::json& a, const nlohmann::json& b) {
  for (const auto& [key, value] : a.items()) {
    if (!b.contains(key)) return key;
    if (value == b[key]) continue;
    if (key == "job" && value.is_object()) return "job." + first_difference(value, b[key]);
    return key;
  }
  for (const auto& [key, value] : b.items()) {
    if (!a.contains(key)) return key;
  }
  return "shard.count";
}

}  // namespace

std::uint64_t merge_shards(const fs::path& out_dir, const std::vector<fs::path>& shard_dirs) {
  if (shard_dirs.empty()) throw Error("merge: no shard directories given");
  std::vector<ShardResult> shards;
  for (const fs::path& dir : shard_dirs) shards.push_back(read_shard(dir));
  const ShardResult& reference = shards.front();
  std::map<std::uint64_t, const ShardResult*> by_index;
  for (const ShardResult& shard : shards) {
    const std::string file = (shard.dir / "clips.json").string();
    if (shard.doc != reference.doc || shard.count != reference.count) {
      throw InputError(file, first_difference(reference.doc, shard.doc),
                       "a shard of a different job than " + reference.dir.string());
    }
    const auto [at, inserted] = by_index.emplace(shard.index, &shard);
    if (!inserted) {
      throw InputError(file, "shard.index",
                       "shard " + std::to_string(shard.index) + "/" + std::to_string(shard.count) +
                           " given twice (also " + at->second->dir.string() + ")");
    }
  }
  for (std::uint64_t i = 0; i < reference.count; ++i) {
    if (by_index.count(i) == 0) {
      throw InputError(reference.dir.string(), "shards",
                       "shard " + std::to_string(i) + "/" + std::to_string(reference.count) +
                           " is missing (" + std::to_string(shards.size()) + " of " +
                           std::to_string(reference.count) + " given)");
    }
  }

  ResultDirectory out(out_dir);
  const nlohmann::json& job = reference.doc["job"];
  const auto merge_arrays = [&](const nlohmann::json& files, bool per_point) {
    for (const auto& [key, name_value] : files.items()) {
      const std::string name = name_value.get<std::string>();
      std::vector<std::uint64_t> shape;
      for (const auto& [index, shard] : by_index) {
        const NpyHeader header = read_npy_header(shard->dir / name);
        const std::uint64_t rows = per_point ? shard->point_count : shard->clip_count;
        if (header.shape.empty() || header.shape[0] != rows) {
          throw InputError((shard->dir / name).string(), "shape",
                           "does not hold the shard's " + std::to_string(rows) + " rows");
        }
        if (shape.empty()) {
          shape = header.shape;
          shape[0] = 0;
        }
        shape[0] += rows;
      }
      NpyWriter writer(out.path(name), read_npy_header(reference.dir / name).type, shape);
      for (const auto& [index, shard] : by_index) copy_npy_data(shard->dir / name, writer);
      writer.finish();
    }
  };
  merge_arrays(job["files"], true);
  merge_arrays(job["clip_columns"], false);
  for (const auto& [index, shard] : by_index) {
    if (!fs::exists(shard->dir / "bvh")) continue;
    fs::create_directories(out.path("bvh"));
    for (const fs::directory_entry& entry : fs::directory_iterator(shard->dir / "bvh")) {
      fs::copy_file(entry.path(), out.path("bvh") / entry.path().filename());
    }
  }
  write_clips_json(out.path("clips.json"), reference.doc);
  out.commit();
  return job.value("clip_count", std::uint64_t{0});
}

}  // namespace massreach
