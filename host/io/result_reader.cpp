// Reading a finished result: clips.json's "job" object and the .npy arrays, nothing else.
#include "massreach/result.hpp"

#include <cmath>
#include <string>

#include "io/job_json.hpp"
#include "io/json_fields.hpp"
#include "massreach/error.hpp"

namespace massreach {

namespace fs = std::filesystem;
namespace jf = json_fields;
using nlohmann::json;

namespace {

constexpr const char* kBuiltIn = "(built-in)";
constexpr const char* kBuiltInHuman = "(built-in human)";

std::string absolute_or(const fs::path& path, const char* empty) {
  return path.empty() ? std::string(empty) : fs::absolute(path).lexically_normal().string();
}

fs::path path_or_empty(const json& job, const char* key, const char* empty,
                       const jf::Context& ctx) {
  const json& value = jf::require(job, key, ctx);
  if (value.is_null()) return {};
  const std::string s = jf::string(value, ctx.field(key));
  return s == empty ? fs::path() : fs::path(s);
}

bool boolean(const json& job, const char* key, const jf::Context& ctx) {
  const json& value = jf::require(job, key, ctx);
  if (!value.is_boolean())
    ctx.field(key).fail("expected true or false, found " + jf::describe(value));
  return value.get<bool>();
}

std::uint64_t count(const json& job, const char* key, const jf::Context& ctx) {
  const json& value = jf::require(job, key, ctx);
  if (!value.is_number_unsigned()) {
    ctx.field(key).fail("expected a non-negative integer, found " + jf::describe(value));
  }
  return value.get<std::uint64_t>();
}

}  // namespace

void record_job_spec(const JobSpec& spec, const std::string& chain_names, json& job) {
  job["demos_file"] = absolute_or(spec.demos_file, kBuiltIn);
  job["demos_units"] = spec.demos_units;
  job["targets_file"] = absolute_or(spec.targets_file, kBuiltIn);
  job["skeleton"] = absolute_or(spec.skeleton_file, kBuiltInHuman);
  job["skeleton_units"] = spec.skeleton_units;
  job["chain"] = chain_names.empty() ? spec.chain : chain_names;
  job["limits_file"] =
      spec.limits_file.empty() ? json(nullptr) : json(absolute_or(spec.limits_file, ""));
  job["body_pose"] = spec.body_pose;
  job["body_frame"] = spec.body_frame ? json(*spec.body_frame) : json(nullptr);
  job["ik"] = spec.ik;
  if (spec.ik) {
    job["ik_settings"] = ik_settings_record(spec.settings);
    job["elbow"] = spec.elbow.empty() ? json(nullptr) : json(spec.elbow);
  }
}

json ik_settings_record(const IkSettings& settings) {
  json record = {{"max_iterations", settings.max_iterations},   {"tolerance", settings.tolerance},
                 {"null_space_gain", settings.null_space_gain}, {"max_step", settings.max_step},
                 {"elbow_weight", settings.elbow_weight},       {"repairs", settings.repairs}};
  // Only orientation-aware jobs: a position-only job's record stays as it was.
  if (settings.orientation_weight > 0.0) {
    record["orientation_weight"] = settings.orientation_weight;
    record["orientation_tolerance"] = settings.orientation_tolerance;
  }
  return record;
}

JobSpec read_job_spec(const json& job, const std::string& file) {
  const jf::Context ctx{file, "job"};
  jf::object(job, ctx);
  if (jf::optional(job, "ik", ctx) == nullptr) {
    ctx.field("ik").fail(
        "missing: this result does not record how it was made (written by an older massreach?)");
  }
  JobSpec spec;
  spec.demos_file = path_or_empty(job, "demos_file", kBuiltIn, ctx);
  if (const json* units = jf::optional(job, "demos_units", ctx)) {
    spec.demos_units = jf::string(*units, ctx.field("demos_units"));
  }
  spec.targets_file = path_or_empty(job, "targets_file", kBuiltIn, ctx);
  const std::string frame = jf::string(jf::require(job, "frame", ctx), ctx.field("frame"));
  if (frame != to_string(FrameKind::ObjectShoulder) && frame != to_string(FrameKind::ObjectHand)) {
    ctx.field("frame").fail("expected object-shoulder or object-hand, found \"" + frame + "\"");
  }
  spec.options.frame = frame == to_string(FrameKind::ObjectShoulder) ? FrameKind::ObjectShoulder
                                                                     : FrameKind::ObjectHand;
  const std::string axis = jf::string(jf::require(job, "axis", ctx), ctx.field("axis"));
  if (axis != to_string(AxisMode::Up) && axis != to_string(AxisMode::Object)) {
    ctx.field("axis").fail("expected up or object, found \"" + axis + "\"");
  }
  spec.options.axis = axis == to_string(AxisMode::Up) ? AxisMode::Up : AxisMode::Object;
  spec.options.scale = boolean(job, "scale", ctx);
  spec.ik = boolean(job, "ik", ctx);
  spec.skeleton_file = path_or_empty(job, "skeleton", kBuiltInHuman, ctx);
  spec.skeleton_units =
      jf::number(jf::require(job, "skeleton_units", ctx), ctx.field("skeleton_units"));
  spec.chain = jf::string(jf::require(job, "chain", ctx), ctx.field("chain"));
  spec.limits_file = path_or_empty(job, "limits_file", "", ctx);
  spec.body_pose = jf::string(jf::require(job, "body_pose", ctx), ctx.field("body_pose"));
  if (!jf::require(job, "body_frame", ctx).is_null())
    spec.body_frame = count(job, "body_frame", ctx);
  if (spec.ik) {
    const jf::Context sctx = ctx.field("ik_settings");
    const json& settings = jf::object(jf::require(job, "ik_settings", ctx), sctx);
    spec.settings.max_iterations =
        static_cast<std::uint32_t>(count(settings, "max_iterations", sctx));
    spec.settings.tolerance =
        jf::number(jf::require(settings, "tolerance", sctx), sctx.field("tolerance"));
    spec.settings.null_space_gain =
        jf::number(jf::require(settings, "null_space_gain", sctx), sctx.field("null_space_gain"));
    spec.settings.max_step =
        jf::number(jf::require(settings, "max_step", sctx), sctx.field("max_step"));
    // Absent in results written before repairs: they had none.
    spec.settings.repairs = 0;
    if (jf::optional(settings, "repairs", sctx) != nullptr) {
      spec.settings.repairs = static_cast<std::uint32_t>(count(settings, "repairs", sctx));
    }
    // Absent in results written before the elbow hint: none, and the default weight.
    if (const json* weight = jf::optional(settings, "elbow_weight", sctx)) {
      spec.settings.elbow_weight = jf::number(*weight, sctx.field("elbow_weight"));
    }
    const json* elbow = jf::optional(job, "elbow", ctx);
    if (elbow != nullptr && !elbow->is_null()) spec.elbow = jf::string(*elbow, ctx.field("elbow"));
    if (const json* weight = jf::optional(settings, "orientation_weight", sctx)) {
      spec.settings.orientation_weight = jf::number(*weight, sctx.field("orientation_weight"));
      spec.settings.orientation_tolerance =
          jf::number(jf::require(settings, "orientation_tolerance", sctx),
                     sctx.field("orientation_tolerance"));
    }
  }
  return spec;
}

json read_clips_document(const fs::path& file) {
  const jf::Context root{file.string(), {}};
  const json doc = jf::parse_file(file);
  const json* format = jf::optional(doc, "format", root);
  if (format != nullptr && *format == "massreach.clips/1") {
    root.field("format").fail(
        "\"massreach.clips/1\" is a `massreach sequence` result; verify, compare and merge read "
        "`massreach retarget` results (\"massreach.clips/2\") only");
  }
  jf::require_format(doc, "massreach.clips/2", root);
  return doc;
}

ResultReader::ResultReader(const fs::path& dir) : dir_(dir) {
  const fs::path clips = dir / "clips.json";
  const std::string file = clips.string();
  if (!fs::exists(clips)) {
    throw InputError(file, "file", "missing: " + dir.string() + " is not a massreach result");
  }
  const json doc = read_clips_document(clips);
  const jf::Context root{file, {}};
  const json& job = jf::object(jf::require(doc, "job", root), root.field("job"));
  const jf::Context ctx = root.field("job");
  job_.spec = read_job_spec(job, file);
  job_.backend = jf::string(jf::require(job, "backend", ctx), ctx.field("backend"));
  job_.device = jf::string(jf::require(job, "device", ctx), ctx.field("device"));
  job_.clip_count = count(job, "clip_count", ctx);
  job_.point_count = count(job, "point_count", ctx);
  if (job_.spec.ik) {
    const json& dofs = jf::array(jf::require(job, "dofs", ctx), ctx.field("dofs"));
    for (std::size_t k = 0; k < dofs.size(); ++k) {
      job_.dofs.push_back(jf::string(dofs[k], ctx.field("dofs").index(k)));
    }
  }

  // Each array must hold the job's points, in the shape run_job writes.
  const auto open = [&](std::optional<NpyReader>& reader, const char* name, NpyType type,
                        std::vector<std::uint64_t> shape) {
    const fs::path path = dir / name;
    if (!fs::exists(path)) throw InputError(path.string(), "file", "missing from the result");
    reader.emplace(path);
    if (reader->type() != type || reader->shape() != shape) {
      std::string expected = type == NpyType::Float32 ? "float32 [" : "uint8 [";
      for (std::size_t i = 0; i < shape.size(); ++i) {
        expected += (i > 0 ? ", " : "") + std::to_string(shape[i]);
      }
      throw InputError(path.string(), "header",
                       "expected " + expected + "] as clips.json's job says");
    }
  };
  open(hand_, "hand.npy", NpyType::Float32, {job_.point_count, 3});
  if (job_.spec.ik) {
    open(joints_, "joints.npy", NpyType::Float32, {job_.point_count, job_.dofs.size()});
    open(ik_error_, "ik_error.npy", NpyType::Float32, {job_.point_count});
    open(ik_status_, "ik_status.npy", NpyType::UInt8, {job_.point_count});
  }
}

void ResultReader::read(std::uint64_t first_point, std::uint32_t frames, ClipReference& out) {
  floats_.resize(std::size_t{frames} * 3);
  hand_->read(first_point * 3, floats_.size(), floats_.data());
  out.hand.resize(frames);
  for (std::uint32_t f = 0; f < frames; ++f) {
    out.hand[f] = glm::dvec3(floats_[f * 3], floats_[f * 3 + 1], floats_[f * 3 + 2]);
  }
  if (!joints_) return;
  const std::size_t dofs = job_.dofs.size();
  floats_.resize(std::size_t{frames} * dofs);
  joints_->read(first_point * dofs, floats_.size(), floats_.data());
  out.joints.assign(floats_.begin(), floats_.end());
  floats_.resize(frames);
  ik_error_->read(first_point, frames, floats_.data());
  out.ik_error.assign(floats_.begin(), floats_.end());
  bytes_.resize(frames);
  ik_status_->read(first_point, frames, bytes_.data());
  out.ik_status.resize(frames);
  for (std::uint32_t f = 0; f < frames; ++f) {
    // A status code outside the enum is a difference like any other: it never matches.
    out.ik_status[f] = static_cast<IkStatus>(bytes_[f]);
  }
}

}  // namespace massreach
