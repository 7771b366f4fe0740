#include "massreach/defaults.hpp"

#include "massreach/skeleton.hpp"

#include <cmath>
#include <random>
#include <string>

#include <glm/geometric.hpp>
#include <glm/gtc/quaternion.hpp>

namespace massreach {

namespace {

constexpr double kSampleRate = 120.0;

// Position on a minimum-jerk reach from a to b (the speed profile of human point-to-point reaches)
// that passes through the via point v half-way.
glm::dvec3 minimum_jerk(const glm::dvec3& a, const glm::dvec3& v, const glm::dvec3& b, double s) {
  const auto profile = [](double u) { return u * u * u * (10.0 - 15.0 * u + 6.0 * u * u); };
  // The via point bends the straight reach: its offset from the chord, scaled by a bump that is 1
  // half-way and has zero value and velocity at both ends.
  const glm::dvec3 chord = a + (b - a) * profile(s);
  const glm::dvec3 bend = v - (a + b) * 0.5;
  const double bump = 16.0 * s * s * (1.0 - s) * (1.0 - s);
  return chord + bend * bump;
}

Demo make_reach(const std::string& name, const glm::dvec3& shoulder, const glm::dvec3& start,
                const glm::dvec3& via, const ObjectPose& object, double duration) {
  Demo demo;
  demo.name = name;
  demo.shoulder = shoulder;
  demo.object = object;
  const int samples = static_cast<int>(std::lround(duration * kSampleRate)) + 1;
  for (int i = 0; i < samples; ++i) {
    const double t = i / kSampleRate;
    demo.time.push_back(t);
    demo.hand.push_back(minimum_jerk(start, via, object.position, t / duration));
  }
  return demo;
}

}  // namespace

DemoSet default_demos() {
  // The recording actor's right shoulder and relaxed hand, in metres (+Y up, facing +Z).
  const glm::dvec3 shoulder{-0.20, 1.41, 0.0};
  const glm::dvec3 rest_hand{-0.34, 0.89, 0.33};
  const glm::dquat upright{1.0, 0.0, 0.0, 0.0};
  DemoSet set;
  set.demos.push_back(make_reach("reach-forward", shoulder, rest_hand, {-0.30, 1.02, 0.45},
                                 {{-0.12, 1.10, 0.50}, upright}, 1.0));
  set.demos.push_back(make_reach("reach-high", shoulder, rest_hand, {-0.32, 1.25, 0.40},
                                 {{-0.20, 1.55, 0.42}, upright}, 1.2));
  set.demos.push_back(make_reach("reach-across", shoulder, rest_hand, {-0.15, 0.98, 0.42},
                                 {{0.05, 1.05, 0.38}, glm::angleAxis(0.6, glm::dvec3(0, 1, 0))},
                                 1.1));
  return set;
}

TargetSet default_targets() {
  TargetSet set;
  for (int ix = 0; ix < 4; ++ix) {
    for (int iy = 0; iy < 4; ++iy) {
      for (int iz = 0; iz < 3; ++iz) {
        Target target;
        target.object.position = {-0.40 + 0.12 * ix, 1.05 + 0.10 * iy, 0.28 + 0.07 * iz};
        target.object.orientation = glm::angleAxis(0.3 * (ix - iy), glm::dvec3(0, 1, 0));
        target.actor = Actor{{0.0, kDefaultHumanPelvisHeight, 0.0}, {1.0, 0.0, 0.0, 0.0}};
        set.targets.push_back(target);
      }
    }
  }
  return set;
}

namespace {

// The built-in demos (cut to `max_frames`, 0: whole) replayed under `frame` against `targets`,
// with IK of the built-in human's right arm, the human standing at the origin.
JobPlan reach_plan(TargetSet targets, std::uint32_t max_frames, FrameKind frame) {
  const Skeleton human = default_human();
  ChainModel chain = make_chain(human, "(built-in human)", "RightArm", "RightHand_end");
  apply_default_limits(chain, human);
  DemoSet demos = default_demos();
  for (Demo& demo : demos.demos) {
    if (max_frames == 0 || demo.hand.size() <= max_frames) continue;
    demo.time.resize(max_frames);
    demo.hand.resize(max_frames);
  }
  const Actor standing{{0.0, kDefaultHumanPelvisHeight, 0.0}, {1.0, 0.0, 0.0, 0.0}};
  for (Target& target : targets.targets) target.actor = standing;
  JobPlan plan;
  const RetargetOptions options{frame, AxisMode::Up, true};
  plan.retarget = make_retarget_plan(
      demos, resolve_situations(targets, "(random reach targets)", options.frame, &chain), options);
  const glm::dmat4 base = chain_base(chain, standing);
  plan.ik = IkPlan{chain, IkSettings{}, std::vector<glm::dmat4>(targets.targets.size(), base)};
  return plan;
}

}  // namespace

JobPlan random_reach_plan(std::uint64_t target_count, std::uint32_t max_frames,
                          std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  TargetSet targets;
  for (std::uint64_t t = 0; t < target_count; ++t) {
    Target target;
    // Objects within reach of the right shoulder, (-0.2, 1.41, 0) with the human standing.
    target.object.position = {-0.2 + 0.18 * u(rng), 1.18 + 0.18 * u(rng), 0.34 + 0.08 * u(rng)};
    target.object.orientation = glm::angleAxis(0.5 * u(rng), glm::dvec3(0, 1, 0));
    targets.targets.push_back(target);
  }
  return reach_plan(std::move(targets), max_frames, FrameKind::ObjectHand);
}

JobPlan spread_reach_plan(std::uint64_t target_count, FrameKind frame, double radius,
                          std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const glm::dvec3 shoulder{-0.2, 1.41, 0.0};  // the standing human's right shoulder
  TargetSet targets;
  while (targets.targets.size() < target_count) {
    const glm::dvec3 offset{u(rng), u(rng), u(rng)};
    const double angle = u(rng);
    if (glm::dot(offset, offset) > 1.0) continue;  // uniform in the ball by rejection
    Target target;
    target.object.position = shoulder + radius * offset;
    target.object.orientation = glm::angleAxis(3.14159265358979 * angle, glm::dvec3(0, 1, 0));
    targets.targets.push_back(target);
  }
  return reach_plan(std::move(targets), 0, frame);
}

JobPlan with_rest_orientation(const JobPlan& plan, double orientation_weight) {
  JobPlan oriented = plan;
  oriented.ik->settings.orientation_weight = orientation_weight;
  const glm::dquat rest =
      effector_rotation(plan.ik->chain, plan.ik->target_base[0], rest_posture(plan.ik->chain));
  oriented.retarget.local_orientations.assign(
      plan.retarget.local_points.size(), encode_orientation(plan.retarget.target_frames[0], rest));
  return oriented;
}

}  // namespace massreach
