#pragma once
// A job of pose targets (hand position and orientation) the built-in human reaches by
// construction, for the orientation-aware IK's end-to-end tests (CPU and Vulkan).
#include <cmath>
#include <vector>

#include <glm/gtc/quaternion.hpp>

#include "massreach/ik.hpp"
#include "massreach/job.hpp"
#include "massreach/plan.hpp"
#include "massreach/skeleton.hpp"

namespace massreach::test {

// A job whose pose targets the built-in human reaches by construction: the demo is a smooth
// in-limit joint path from the rest posture of the job's own arm (the chain and body pose
// prepare_job makes, with the wrist), recorded as the hand's path and orientation; target 0 is the
// demo's own situation, and target 1 the whole situation turned about the vertical and moved (actor
// and object together), so the frame change maps the recording onto a path the turned arm makes
// with the same joint angles (under --frame object-shoulder: the shoulder is where the demo's was;
// object-hand's start hand would be the rest posture's).
struct PoseJob {
  DemoSet demos;
  TargetSet targets;
  std::vector<glm::dquat> turns;  // the frame change per target, as a rotation
  std::vector<glm::dquat> recorded;
};

inline PoseJob reachable_pose_job(double orientation_weight) {
  JobSpec spec;
  spec.ik = true;
  spec.settings.orientation_weight = orientation_weight;
  const VirtualHuman human = load_virtual_human(spec);
  const ChainModel& chain = human.chain;
  const Actor actor{{0.0, kDefaultHumanPelvisHeight, 0.0}, {1.0, 0.0, 0.0, 0.0}};
  const glm::dmat4 base = chain_base(chain, actor);
  PoseJob job;
  Demo demo;
  demo.name = "pose-reach";
  const double pi = 3.14159265358979323846;
  for (int f = 0; f < 90; ++f) {
    const double t = f / 120.0;
    // From the rest posture (where each clip's solve starts, so it follows the path's own
    // branch) toward a posture inside the limits, smoothly.
    const double s = 0.5 * (1.0 - std::cos(2.0 * pi * 0.6 * t));
    std::vector<double> q;
    for (std::size_t k = 0; k < chain.dofs.size(); ++k) {
      const ChainDof& d = chain.dofs[k];
      const double away =
          0.5 * (d.lower + d.upper) + 0.2 * (d.upper - d.lower) * std::sin(double(k));
      q.push_back(d.rest + s * (away - d.rest));
    }
    demo.time.push_back(t);
    demo.hand.push_back(effector_position(chain, base, q));
    demo.hand_orientation.push_back(effector_rotation(chain, base, q));
  }
  demo.shoulder = glm::dvec3(base * glm::dvec4(chain.dofs[0].offset, 1.0));
  demo.object.position = {-0.35, 1.1, 0.45};
  job.recorded = demo.hand_orientation;
  job.demos.demos.push_back(demo);

  const glm::dquat turn = glm::angleAxis(1.1, glm::dvec3(0.0, 1.0, 0.0));
  const glm::dvec3 move{0.7, 0.0, -1.2};
  Target same;
  same.object = demo.object;
  same.actor = actor;
  Target turned;
  turned.object.position = turn * demo.object.position + move;
  turned.object.orientation = turn;
  turned.actor = Actor{turn * actor.root_position + move, turn};
  job.targets.targets = {same, turned};
  job.turns = {glm::dquat(1.0, 0.0, 0.0, 0.0), turn};
  return job;
}

}  // namespace massreach::test
