#include "massreach/plan.hpp"

#include <algorithm>
#include <atomic>
#include <cstdio>
#include <string>

#include <glm/geometric.hpp>

#include "massreach/body_pose.hpp"
#include "massreach/defaults.hpp"
#include "massreach/error.hpp"
#include "massreach/io.hpp"
#include "massreach/take.hpp"

namespace massreach {

std::uint64_t PlanIdentity::next() {
  static std::atomic<std::uint64_t> counter{0};
  return ++counter;
}

Situation demo_situation(const Demo& demo) {
  return Situation{demo.object, demo.shoulder, demo.hand.empty() ? demo.shoulder : demo.hand[0]};
}

namespace {

const glm::dvec3& anchor_of(const Situation& s, FrameKind kind) {
  return kind == FrameKind::ObjectShoulder ? s.shoulder : s.hand;
}

}  // namespace

RetargetPlan make_retarget_plan(const DemoSet& demos, const std::vector<Situation>& targets,
                                const RetargetOptions& options) {
  if (demos.demos.empty()) throw Error("the job has no demonstrations");
  if (targets.empty()) throw Error("the job has no targets");
  RetargetPlan plan;
  plan.options = options;
  plan.target_count = targets.size();
  plan.demo_first_point.push_back(0);
  for (const Demo& demo : demos.demos) {
    const Situation situation = demo_situation(demo);
    const Frame frame = build_frame(situation.object, anchor_of(situation, options.frame), demos.up,
                                    options.axis, options.scale);
    for (const glm::dvec3& p : demo.hand) plan.local_points.push_back(encode(frame, p));
    plan.demo_first_point.push_back(plan.local_points.size());
    plan.demo_flags.push_back(frame.flags);
    plan.demo_frame_time.push_back(demo.time.size() > 1 ? demo.time[1] - demo.time[0] : 0.0);
    plan.demo_names.push_back(demo.name);
  }
  plan.target_frames.reserve(targets.size());
  for (const Situation& target : targets) {
    plan.target_frames.push_back(build_frame(target.object, anchor_of(target, options.frame),
                                             demos.up, options.axis, options.scale));
  }
  return plan;
}

namespace {

// The actor's own anchor, unless the target gives one: then the two must agree (a shoulder given
// for another body would have the arm solve the wrong situation).
glm::dvec3 checked_anchor(const std::optional<glm::dvec3>& given, const glm::dvec3& actors,
                          const std::string& file, std::size_t target, const char* field) {
  if (!given) return actors;
  const double distance = glm::length(*given - actors);
  if (!(distance <= kSituationTolerance)) {
    char what[320];
    std::snprintf(what, sizeof what,
                  "is %.3g m from the actor's %s by the skeleton (%.4g, %.4g, %.4g), more than "
                  "%.3g m: give the actor whose %s it is, or leave it out",
                  distance, field, actors.x, actors.y, actors.z, kSituationTolerance, field);
    throw InputError(file, "targets[" + std::to_string(target) + "]." + field, what);
  }
  return *given;
}

}  // namespace

std::vector<Situation> resolve_situations(const TargetSet& targets, const std::string& file,
                                          FrameKind kind, const ChainModel* chain) {
  std::vector<Situation> situations;
  situations.reserve(targets.targets.size());
  const std::vector<double> rest = chain != nullptr ? rest_posture(*chain) : std::vector<double>{};
  for (std::size_t i = 0; i < targets.targets.size(); ++i) {
    const Target& target = targets.targets[i];
    Situation s{target.object, {}, {}};
    if (chain != nullptr) {
      const glm::dmat4 base = chain_base(*chain, target.actor.value_or(Actor{}));
      s.shoulder =
          checked_anchor(target.shoulder, glm::dvec3(base * glm::dvec4(chain->dofs[0].offset, 1.0)),
                         file, i, "shoulder");
      s.hand = checked_anchor(target.hand, effector_position(*chain, base, rest), file, i, "hand");
    } else {
      const auto& needed = kind == FrameKind::ObjectShoulder ? target.shoulder : target.hand;
      if (!needed) {
        throw InputError(file, "targets[" + std::to_string(i) + "]",
                         std::string("missing \"") +
                             (kind == FrameKind::ObjectShoulder ? "shoulder" : "hand") +
                             "\" (give it, or give --skeleton so it comes from the actor)");
      }
      s.shoulder = target.shoulder.value_or(*needed);
      s.hand = target.hand.value_or(*needed);
    }
    situations.push_back(s);
  }
  return situations;
}

Skeleton load_skeleton(const std::string& file, double metres_per_unit) {
  Skeleton skeleton = file.empty() ? default_human() : read_bvh(file).skeleton;
  if (metres_per_unit != 1.0) scale_skeleton(skeleton, metres_per_unit);
  return skeleton;
}

namespace {

// The chain the user named, or the arm of a known naming scheme.
std::pair<std::string, std::string> chain_names(const std::string& chain_arg,
                                                const Skeleton& skeleton, const std::string& file) {
  if (!chain_arg.empty()) {
    const auto colon = chain_arg.find(':');
    if (colon == std::string::npos || colon == 0 || colon + 1 == chain_arg.size()) {
      throw InputError("--chain", chain_arg, "expected BASE:EFFECTOR joint names");
    }
    return {chain_arg.substr(0, colon), chain_arg.substr(colon + 1)};
  }
  if (auto names = known_arm_chain(skeleton, false)) return *names;
  throw InputError(file, "hierarchy", "no known right-arm joint names; give --chain BASE:EFFECTOR");
}

}  // namespace

ChainModel load_chain(const Skeleton& skeleton, const std::string& skeleton_name,
                      const std::string& chain_arg, const std::string& limits_file) {
  const auto [base, effector] = chain_names(chain_arg, skeleton, skeleton_name);
  ChainModel chain = make_chain(skeleton, skeleton_name, base, effector);
  if (limits_file.empty()) {
    apply_default_limits(chain, skeleton);
  } else {
    apply_limits(chain, limits_file);
  }
  return chain;
}

std::vector<double> load_body_pose(const Skeleton& skeleton, const std::string& skeleton_file,
                                   const std::string& pose, std::optional<std::uint64_t> frame) {
  if (frame) {
    if (skeleton_file.empty()) {
      throw InputError("--body-frame", std::to_string(*frame),
                       "needs --skeleton: the built-in human has no recorded frames");
    }
    return motion_frame(skeleton, read_bvh(skeleton_file).motion, skeleton_file, *frame);
  }
  if (pose == "natural") return natural_body_pose(skeleton);
  return std::vector<double>(skeleton.channel_count, 0.0);
}

namespace {

// A massreach.demos/1 file, or a BVH take segmented with the default rules.
DemoSet read_demo_source(const JobSpec& spec) {
  const std::string extension = spec.demos_file.extension().string();
  if (extension != ".bvh" && extension != ".BVH") return read_demos(spec.demos_file);
  TakeOptions take;
  take.joints.metres_per_unit = parse_units(spec.demos_units, "--demos-units");
  return read_take_demos(spec.demos_file, take);
}

}  // namespace

VirtualHuman load_virtual_human(const JobSpec& spec) {
  VirtualHuman human;
  human.name = spec.skeleton_file.empty() ? "(built-in human)" : spec.skeleton_file.string();
  human.skeleton = load_skeleton(spec.skeleton_file.string(), spec.skeleton_units);
  human.chain = load_chain(human.skeleton, human.name, spec.chain, spec.limits_file.string());
  human.body_pose =
      load_body_pose(human.skeleton, spec.skeleton_file.string(), spec.body_pose, spec.body_frame);
  if (!spec.limits_file.empty()) {
    apply_body_rest(spec.limits_file, human.skeleton, human.chain, human.body_pose);
  }
  follow_body_pose(human.chain, human.skeleton, human.body_pose);
  return human;
}

PreparedJob prepare_job(const JobSpec& spec) {
  PreparedJob job;
  job.spec = spec;
  const bool built_in_targets = spec.targets_file.empty();
  job.demos = spec.demos_file.empty() ? default_demos() : read_demo_source(spec);
  job.targets = built_in_targets ? default_targets() : read_targets(spec.targets_file);
  const std::string targets_name = built_in_targets ? "(built-in)" : spec.targets_file.string();

  // The virtual human: the given skeleton, or the built-in one when IK runs or a target leaves
  // its shoulder or hand to the actor.
  job.skeleton_name = spec.skeleton_file.empty() ? "(built-in human)" : spec.skeleton_file.string();
  const bool anchors_from_actor =
      std::any_of(job.targets.targets.begin(), job.targets.targets.end(),
                  [](const Target& t) { return !t.shoulder || !t.hand; });
  if (!spec.skeleton_file.empty() || spec.ik || anchors_from_actor) {
    VirtualHuman human = load_virtual_human(spec);
    job.skeleton = std::move(human.skeleton);
    job.chain = std::move(human.chain);
    job.body_pose = std::move(human.body_pose);
  }

  job.situations = resolve_situations(job.targets, targets_name, spec.options.frame,
                                      job.chain ? &*job.chain : nullptr);
  job.plan.retarget = make_retarget_plan(job.demos, job.situations, spec.options);
  if (spec.ik) {
    IkPlan ik{*job.chain, spec.settings, {}};
    ik.settings.elbow = make_elbow_hint(*job.chain, spec.elbow);
    for (const Target& target : job.targets.targets) {
      const Actor actor = target.actor.value_or(Actor{});
      ik.target_base.push_back(chain_base(*job.chain, actor));
      job.actors.push_back(actor);
    }
    job.plan.ik = std::move(ik);
  }
  return job;
}

}  // namespace massreach
