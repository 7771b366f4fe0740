#include "massreach/plan.hpp"

#include <atomic>
#include <string>

#include "massreach/error.hpp"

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
          target.shoulder.value_or(glm::dvec3(base * glm::dvec4(chain->dofs[0].offset, 1.0)));
      s.hand = target.hand.value_or(effector_position(*chain, base, rest));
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

}  // namespace massreach
