// The reach map (host/cpu/reach_map.hpp), by which the repairs rule out anchors unsolved.
#include <cmath>
#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include <catch2/catch.hpp>

#include "cpu/ik_solver.hpp"
#include "cpu/reach_map.hpp"
#include "massreach/defaults.hpp"
#include "massreach/frames.hpp"
#include "massreach/ik.hpp"

using namespace massreach;

namespace {

// Calls visit(offset) for each point of a grid around the chain's first joint, a tenth of its reach
// apart, out to 1.2 reach along each axis (the chain's base frame, offsets from the joint).
template <class Visit>
void around_first_joint(const ChainModel& chain, const Visit& visit) {
  const double step = chain_reach(chain) / 10.0;
  for (int i = -12; i <= 12; ++i) {
    for (int j = -12; j <= 12; ++j) {
      for (int k = -12; k <= 12; ++k) visit(glm::dvec3(i, j, k) * step);
    }
  }
}

}  // namespace

TEST_CASE("the reach map rules out only targets that no start reaches within the limits",
          "[cpu][ik]") {
  // Every other frame of a hard job's clips (objects within 0.6 m of the shoulder: many frames
  // beyond the limits), each solved as an anchor is: from rest within the limits alone, with the
  // seeds. None that converges may lie where the map finds no sampled effector position near, and
  // the map must rule out a good share of those that fail, or the repairs gain nothing by it.
  const JobPlan plan = spread_reach_plan(12, FrameKind::ObjectShoulder, 0.6, 23);
  const RetargetPlan& rp = plan.retarget;
  const ChainModel& chain = plan.ik->chain;
  const std::shared_ptr<const ReachMap> map = reach_map(chain);
  IkWorkspace ws;
  std::uint64_t converged = 0, failed = 0, ruled_out_failed = 0, ruled_out_converged = 0;
  for (std::uint64_t clip = 0; clip < rp.clip_count(); ++clip) {
    const Frame& frame = rp.target_frames[rp.target_of(clip)];
    const glm::dmat4& base = plan.ik->target_base[rp.target_of(clip)];
    const std::uint64_t first = rp.demo_first_point[rp.demo_of(clip)];
    for (std::uint32_t f = 0; f < rp.clip_frames(clip); f += 2) {
      const glm::dvec3 target = decode(frame, rp.local_points[first + f]);
      std::vector<double> q = rest_posture(chain);
      detail::ClipState state;
      const FrameSolve solve =
          detail::solve<double>(chain, plan.ik->settings, base, target, std::span(q), 0.0, state,
                                ws.columns.data(), ws.joints.data());
      if (solve.status == IkStatus::Unreachable) continue;
      const bool near = map->near(base, target);
      if (solve.status == IkStatus::Converged) {
        ++converged;
        ruled_out_converged += !near;
      } else {
        ++failed;
        ruled_out_failed += !near;
      }
    }
  }
  INFO(converged << " converged (" << ruled_out_converged << " ruled out), " << failed
                 << " failed (" << ruled_out_failed << " ruled out)");
  CHECK(converged > 1000);
  CHECK(failed > 200);
  CHECK(ruled_out_converged == 0);
  CHECK(ruled_out_failed * 4 > failed);
}

TEST_CASE("the reach map follows the chain's limits and is kept for the same chain", "[cpu][ik]") {
  // The same chain (a copy) gets the same map; narrower limits a new one, which finds fewer of a
  // grid of targets around the shoulder near. Neither finds a target near that lies further from
  // the first joint than the reach and the two cells' diagonals a near cell may span.
  ChainModel chain = spread_reach_plan(1, FrameKind::ObjectShoulder, 0.6, 3).ik->chain;
  const std::shared_ptr<const ReachMap> wide = reach_map(chain);
  CHECK(reach_map(ChainModel(chain)) == wide);
  for (ChainDof& dof : chain.dofs) dof.upper = dof.lower + 0.5 * (dof.upper - dof.lower);
  const std::shared_ptr<const ReachMap> narrow = reach_map(chain);
  REQUIRE(narrow != wide);
  const double reach = chain_reach(chain);
  const glm::dmat4 base(1.0);
  std::uint64_t near_wide = 0, near_narrow = 0, beyond_near = 0;
  around_first_joint(chain, [&](const glm::dvec3& offset) {
    const glm::dvec3 target = chain.dofs[0].offset + offset;
    const bool w = wide->near(base, target), n = narrow->near(base, target);
    near_wide += w;
    near_narrow += n;
    beyond_near +=
        (w || n) && glm::length(offset) > (1.0 + 2.0 * std::sqrt(3.0) * kReachMapCell) * reach;
  });
  INFO("near the wide map " << near_wide << ", the narrow one " << near_narrow);
  CHECK(near_narrow > 0);
  CHECK(near_narrow < near_wide);
  CHECK(beyond_near == 0);
}

TEST_CASE("the reach map is the same on any number of threads", "[cpu][ik]") {
  // Its postures come from a counter, not a generator each thread steps: built on 1 thread and on
  // 3, every target of a grid around the shoulder (near and not) gets the same answer.
  const ChainModel chain = spread_reach_plan(1, FrameKind::ObjectShoulder, 0.6, 3).ik->chain;
  const ReachMap one(chain, 1), three(chain, 3);
  const glm::dmat4 base(1.0);
  std::uint64_t near = 0, differ = 0, targets = 0;
  around_first_joint(chain, [&](const glm::dvec3& offset) {
    const glm::dvec3 target = chain.dofs[0].offset + offset;
    const bool a = one.near(base, target);
    near += a;
    differ += a != three.near(base, target);
    ++targets;
  });
  INFO(near << " of " << targets << " targets near");
  CHECK(near > 0);
  CHECK(near < targets);
  CHECK(differ == 0);
}
