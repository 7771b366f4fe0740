#include "massreach/sequence.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include <glm/geometric.hpp>
#include <nlohmann/json.hpp>

#include "io/clip_bvh.hpp"
#include "io/job_json.hpp"
#include "io/json_fields.hpp"
#include "io/json_output.hpp"
#include "io/result_dir.hpp"
#include "massreach/error.hpp"
#include "massreach/frames.hpp"
#include "massreach/interrupt.hpp"
#include "massreach/io.hpp"
#include "massreach/plan.hpp"
#include "model/joint_step.hpp"

namespace massreach {

namespace {

using nlohmann::json;
namespace jf = json_fields;

std::size_t read_demo_choice(const json& value, const DemoSet& demos, const jf::Context& ctx) {
  if (value.is_string()) {
    const std::string name = value.get<std::string>();
    for (std::size_t d = 0; d < demos.demos.size(); ++d) {
      if (demos.demos[d].name == name) return d;
    }
    std::string names;
    for (const Demo& demo : demos.demos) names += (names.empty() ? "" : ", ") + demo.name;
    ctx.fail("no demo named \"" + name + "\" (the demos are: " + names + ")");
  }
  if (!value.is_number_unsigned() || value.get<std::uint64_t>() >= demos.demos.size()) {
    ctx.fail("expected a demo name or an index below " + std::to_string(demos.demos.size()) +
             ", found " + jf::describe(value));
  }
  return value.get<std::size_t>();
}

// The minimum-jerk weight: 0 at u = 0, 1 at u = 1, zero velocity and acceleration at both ends.
double smooth_step(double u) {
  return u * u * u * (10.0 - 15.0 * u + 6.0 * u * u);
}

double max_abs_difference(std::span<const double> a, std::span<const double> b) {
  double largest = 0.0;
  for (std::size_t k = 0; k < a.size(); ++k) largest = std::max(largest, std::abs(a[k] - b[k]));
  return largest;
}

}  // namespace

SequenceSpec read_sequence(const std::filesystem::path& path, const DemoSet& demos) {
  const jf::Context root{path.string(), {}};
  const json doc = jf::parse_document(path, "massreach.sequence/1");
  jf::only_fields(doc, {"format", "actor", "objects"}, root);
  SequenceSpec spec;
  if (const json* a = jf::optional(doc, "actor", root)) {
    jf::only_fields(*a, {"position", "orientation"}, root.field("actor"));
    const ObjectPose pose = jf::read_pose(*a, root.field("actor"));
    spec.actor = Actor{pose.position, pose.orientation};
  }
  const jf::Context objects_ctx = root.field("objects");
  const json& objects = jf::array(jf::require(doc, "objects", root), objects_ctx);
  if (objects.empty()) objects_ctx.fail("expected at least one object, found an empty array");
  for (std::size_t i = 0; i < objects.size(); ++i) {
    const jf::Context ctx = objects_ctx.index(i);
    jf::only_fields(objects[i], {"position", "orientation", "demo"}, ctx);
    SequenceReach reach;
    reach.object = jf::read_pose(objects[i], ctx);
    if (const json* d = jf::optional(objects[i], "demo", ctx)) {
      reach.demo = read_demo_choice(*d, demos, ctx.field("demo"));
    }
    spec.reaches.push_back(reach);
  }
  return spec;
}

std::size_t nearest_demo(const DemoSet& demos, FrameKind frame, const glm::dvec3& shoulder,
                         const glm::dvec3& hand, const glm::dvec3& object) {
  const glm::dvec3 wanted = object - (frame == FrameKind::ObjectShoulder ? shoulder : hand);
  std::size_t best = 0;
  double best_distance = std::numeric_limits<double>::infinity();
  for (std::size_t d = 0; d < demos.demos.size(); ++d) {
    const Situation s = demo_situation(demos.demos[d]);
    const glm::dvec3 recorded =
        s.object.position - (frame == FrameKind::ObjectShoulder ? s.shoulder : s.hand);
    const double distance = glm::length(recorded - wanted);
    if (distance < best_distance) {
      best = d;
      best_distance = distance;
    }
  }
  return best;
}

SequenceResult play_sequence(const DemoSet& demos, const SequenceSpec& spec,
                             const ChainModel& chain, const SequenceOptions& options,
                             Backend& backend, const std::string& objects_file) {
  if (spec.reaches.empty()) throw Error("the sequence has no reaches");
  const std::size_t dofs = chain.dofs.size();
  const glm::dmat4 base = chain_base(chain, spec.actor);
  const glm::dvec3 shoulder(base * glm::dvec4(chain.dofs[0].offset, 1.0));
  std::vector<double> pose = rest_posture(chain);

  SequenceResult result;
  result.start_hand = effector_position(chain, base, pose);
  glm::dvec3 hand = result.start_hand;
  IkWorkspace ws;
  for (std::size_t r = 0; r < spec.reaches.size(); ++r) {
    throw_if_interrupted();  // SIGINT/SIGTERM: stop between reaches, before anything is written
    const SequenceReach& reach = spec.reaches[r];
    const std::size_t d = reach.demo.value_or(
        nearest_demo(demos, options.retarget.frame, shoulder, hand, reach.object.position));
    const DemoSet demo{demos.up, {demos.demos[d]}};
    JobPlan plan;
    plan.retarget =
        make_retarget_plan(demo, {Situation{reach.object, shoulder, hand}}, options.retarget);
    const double frame_time = plan.retarget.demo_frame_time[0];
    if (r == 0) result.frame_time = frame_time;
    if (std::abs(frame_time - result.frame_time) > 1e-9 * result.frame_time) {
      throw InputError(objects_file, "objects[" + std::to_string(r) + "]",
                       "demo \"" + demo.demos[0].name + "\" runs at " + std::to_string(frame_time) +
                           " s per frame, the sequence at " + std::to_string(result.frame_time) +
                           " (one BVH has one frame rate: resample the demos)");
    }
    const ChunkResult decoded = backend.run(plan, ClipRange{0, 1});
    const std::uint32_t frames = plan.retarget.clip_frames(0);
    std::vector<glm::dvec3> path(frames);
    for (std::uint32_t f = 0; f < frames; ++f) {
      path[f] = {decoded.hand[3 * f], decoded.hand[3 * f + 1], decoded.hand[3 * f + 2]};
    }

    SequenceClip clip;
    clip.demo = d;
    clip.first_frame = result.hand.size();
    clip.frame_count = frames;
    clip.flags = plan.retarget.clip_flags(0);
    clip.replay_start = path.front();
    if (r > 0 && options.blend_seconds > 0.0) {
      // The blend never outlasts the reach, so the reach still ends where it was replayed to.
      const double blend = std::min(options.blend_seconds, frame_time * (frames - 1));
      const glm::dvec3 offset = hand - path.front();
      for (std::uint32_t f = 0; f < frames && f * frame_time < blend; ++f) {
        path[f] += offset * (1.0 - smooth_step(f * frame_time / blend));
      }
    }

    const std::vector<double> start = pose;
    std::vector<double> joints(std::size_t{frames} * dofs);
    std::vector<FrameSolve> solves(frames);
    solve_clip(chain, options.ik, base, path, frame_time, start, joints, solves, ws, {},
               r == 0 ? ClipStart::Rest : ClipStart::Held);
    clip.max_joint_step = max_joint_step(std::span<const double>(joints), dofs);
    if (r > 0) {
      const SequenceClip& previous = result.clips.back();
      const std::span<const double> first(joints.data(), dofs);
      Junction j;
      j.gap = glm::length(clip.replay_start - hand);
      j.played_gap = glm::length(path.front() - hand);
      j.effector_jump = glm::length(effector_position(chain, base, first) -
                                    effector_position(chain, base, start));
      j.max_joint_jump = max_abs_difference(first, start);
      j.max_reach_step = std::max(previous.max_joint_step, clip.max_joint_step);
      result.junctions.push_back(j);
    }
    std::copy(joints.end() - std::ptrdiff_t(dofs), joints.end(), pose.begin());
    hand = path.back();
    result.clips.push_back(clip);
    result.hand.insert(result.hand.end(), path.begin(), path.end());
    result.joints.insert(result.joints.end(), joints.begin(), joints.end());
    result.solves.insert(result.solves.end(), solves.begin(), solves.end());
  }
  return result;
}

void write_sequence(const SequenceResult& result, const DemoSet& demos, const SequenceSpec& spec,
                    const Skeleton& skeleton, const ChainModel& chain,
                    std::span<const double> body_pose, const SequenceOptions& options,
                    const SequenceOutput& output) {
  ResultDirectory dir(output.out_dir);
  const std::uint64_t frames = result.hand.size();
  const std::uint64_t dofs = chain.dofs.size();

  std::vector<float> hand;
  hand.reserve(frames * 3);
  for (const glm::dvec3& p : result.hand) {
    for (int k = 0; k < 3; ++k) hand.push_back(static_cast<float>(p[k]));
  }
  const std::vector<float> joints(result.joints.begin(), result.joints.end());
  std::vector<float> ik_error;
  std::vector<std::uint8_t> ik_status;
  for (const FrameSolve& s : result.solves) {
    ik_error.push_back(static_cast<float>(s.error));
    ik_status.push_back(static_cast<std::uint8_t>(s.status));
  }
  const auto write_npy = [&](const char* name, NpyType type, std::vector<std::uint64_t> shape,
                             const auto& values) {
    NpyWriter writer(dir.path(name), type, std::move(shape));
    writer.write(std::span(values));
    writer.finish();
  };
  write_npy("hand.npy", NpyType::Float32, {frames, 3}, hand);
  write_npy("joints.npy", NpyType::Float32, {frames, dofs}, joints);
  write_npy("ik_error.npy", NpyType::Float32, {frames}, ik_error);
  write_npy("ik_status.npy", NpyType::UInt8, {frames}, ik_status);
  write_clip_bvh(dir.path("sequence.bvh"), skeleton, chain, spec.actor, joints, result.frame_time,
                 body_pose);

  json dof_names = json::array();
  for (const ChainDof& dof : chain.dofs) dof_names.push_back(dof.name);
  json doc = {{"format", "massreach.clips/1"},
              {"job",
               {{"kind", "sequence"},
                {"frame", to_string(options.retarget.frame)},
                {"axis", to_string(options.retarget.axis)},
                {"scale", options.retarget.scale},
                {"blend_seconds", options.blend_seconds},
                {"backend", output.backend},
                {"device", output.device},
                {"demos_file", output.demos_file},
                {"objects_file", output.objects_file},
                {"ik_settings", ik_settings_record(options.ik)},
                {"elbow", output.elbow.empty() ? json(nullptr) : json(output.elbow)},
                {"demo_count", demos.demos.size()},
                {"target_count", result.clips.size()},
                {"clip_count", result.clips.size()},
                {"point_count", frames},
                {"clip_index", "the reach's place in the sequence"},
                {"dofs", dof_names},
                {"ik_status_codes", {"converged", "iteration-cap", "unreachable", "limit-bound"}},
                {"files",
                 {{"hand", "hand.npy"},
                  {"joints", "joints.npy"},
                  {"ik_error", "ik_error.npy"},
                  {"ik_status", "ik_status.npy"},
                  {"bvh", "sequence.bvh"}}},
                {"bvh_frame_count", frames},
                {"start_hand", {result.start_hand.x, result.start_hand.y, result.start_hand.z}}}},
              {"clips", json::array()},
              {"junctions", json::array()}};
  for (std::size_t r = 0; r < result.clips.size(); ++r) {
    const SequenceClip& clip = result.clips[r];
    std::uint64_t counts[4] = {0, 0, 0, 0};
    double max_error = 0.0;
    for (std::uint64_t f = clip.first_frame; f < clip.first_frame + clip.frame_count; ++f) {
      ++counts[static_cast<int>(result.solves[f].status)];
      max_error = std::max(max_error, result.solves[f].error);
    }
    const ObjectPose& object = spec.reaches[r].object;
    doc["clips"].push_back({{"index", r},
                            {"demo", clip.demo},
                            {"demo_name", demos.demos[clip.demo].name},
                            {"target", r},
                            {"object", {object.position.x, object.position.y, object.position.z}},
                            {"frame_offset", clip.first_frame},
                            {"frame_count", clip.frame_count},
                            {"frame_time", result.frame_time},
                            {"flags", frame_flag_names(clip.flags)},
                            {"ik",
                             {{"max_error", max_error},
                              {"max_joint_step", clip.max_joint_step},
                              {"converged", counts[0]},
                              {"iteration_cap", counts[1]},
                              {"unreachable", counts[2]},
                              {"limit_bound", counts[3]}}}});
  }
  for (std::size_t j = 0; j < result.junctions.size(); ++j) {
    const Junction& junction = result.junctions[j];
    doc["junctions"].push_back({{"after_clip", j},
                                {"gap", junction.gap},
                                {"played_gap", junction.played_gap},
                                {"effector_jump", junction.effector_jump},
                                {"max_joint_jump", junction.max_joint_jump},
                                {"max_reach_step", junction.max_reach_step}});
  }
  write_json(dir.path("clips.json"), doc);
  throw_if_interrupted();  // a signal while writing: the DIR.partial goes, any earlier result stays
  dir.commit();
}

}  // namespace massreach
