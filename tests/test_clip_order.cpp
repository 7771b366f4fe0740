// difficulty_order(): the order the Vulkan backend dispatches a chunk's IK clips in.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numeric>
#include <vector>

#include <catch2/catch.hpp>
#include <glm/geometric.hpp>

#include "massreach/backend.hpp"
#include "massreach/clip_order.hpp"
#include "massreach/defaults.hpp"

using namespace massreach;

namespace {

// The angle at the chain's first joint between the clip's last hand target and the effector of
// the mid-limits posture, computed in world coordinates (difficulty_order works in the base frame).
double world_angle(const JobPlan& plan, std::uint64_t clip) {
  const RetargetPlan& rp = plan.retarget;
  const ChainModel& chain = plan.ik->chain;
  const glm::dmat4& base = plan.ik->target_base[rp.target_of(clip)];
  std::vector<double> middle;
  for (const ChainDof& dof : chain.dofs) middle.push_back(0.5 * (dof.lower + dof.upper));
  const glm::dvec3 pivot = glm::dvec3(base * glm::dvec4(chain.dofs.front().offset, 1.0));
  const glm::dvec3 centre = effector_position(chain, base, middle);
  const std::uint64_t last = rp.demo_first_point[rp.demo_of(clip)] + rp.clip_frames(clip) - 1;
  const glm::dvec3 target = decode(rp.target_frames[rp.target_of(clip)], rp.local_points[last]);
  return std::acos(std::clamp(
      glm::dot(glm::normalize(target - pivot), glm::normalize(centre - pivot)), -1.0, 1.0));
}

}  // namespace

TEST_CASE(
    "difficulty_order sorts a chunk by frame count, then by the target's angle from the "
    "limit box's centre, both descending",
    "[cpu][ik]") {
  const JobPlan plan = spread_reach_plan(40, FrameKind::ObjectShoulder, 0.6, 7);
  // A range across a demo boundary, so it holds clips of two frame counts.
  const ClipRange range{25, 50};
  REQUIRE(plan.retarget.clip_frames(25) != plan.retarget.clip_frames(74));
  std::vector<std::uint32_t> order{99, 98};  // overwritten
  difficulty_order(plan, range, order);
  REQUIRE(order.size() == range.count);
  std::vector<std::uint32_t> sorted = order;
  std::sort(sorted.begin(), sorted.end());
  std::vector<std::uint32_t> positions(range.count);
  std::iota(positions.begin(), positions.end(), 0u);
  CHECK(sorted == positions);
  CHECK(order != positions);
  std::uint64_t frame_steps = 0;
  for (std::size_t k = 1; k < order.size(); ++k) {
    const std::uint64_t a = range.first + order[k - 1], b = range.first + order[k];
    INFO("positions " << order[k - 1] << ", " << order[k]);
    REQUIRE(plan.retarget.clip_frames(a) >= plan.retarget.clip_frames(b));
    if (plan.retarget.clip_frames(a) > plan.retarget.clip_frames(b)) {
      ++frame_steps;
      continue;
    }
    CHECK(world_angle(plan, a) + 1e-9 >= world_angle(plan, b));
  }
  CHECK(frame_steps == 1);
}

TEST_CASE("difficulty_order puts the costly clips of a hard job together", "[cpu][ik]") {
  // One demo's clips against objects within 0.6 m of the shoulder: the third of them it ranks
  // most difficult (first) takes far more reference iterations per frame than the third it ranks
  // least (last), and the middle third lies between. (More than 3x before the repairs ruled out
  // anchors by the reach map, which the most difficult clips' repairs try most: 5.2 against 1.7
  // iterations per frame then, 4.2 now.)
  const JobPlan plan = spread_reach_plan(60, FrameKind::ObjectShoulder, 0.6, 31);
  const ClipRange range{0, 60};
  std::vector<std::uint32_t> order;
  difficulty_order(plan, range, order);
  IkWorkspace ws;
  ClipReference clip;
  const auto iterations_per_frame = [&](std::size_t from, std::size_t to) {
    std::uint64_t iterations = 0, frames = 0;
    for (std::size_t k = from; k < to; ++k) {
      reference_clip(plan, range.first + order[k], ws, clip);
      for (std::uint32_t n : clip.ik_iterations) iterations += n;
      frames += clip.ik_iterations.size();
    }
    return double(iterations) / double(frames);
  };
  const double hard = iterations_per_frame(0, 20);
  const double middle = iterations_per_frame(20, 40);
  const double easy = iterations_per_frame(40, 60);
  INFO("reference iterations per frame: least difficult third " << easy << ", middle " << middle
                                                                << ", most " << hard);
  CHECK(hard > 2.0 * easy);
  CHECK(hard > middle);
  CHECK(middle > easy);
}

TEST_CASE("difficulty_order keeps the chunk order without IK and for a single clip", "[cpu]") {
  JobPlan plan = spread_reach_plan(10, FrameKind::ObjectShoulder, 0.6, 7);
  std::vector<std::uint32_t> order;
  difficulty_order(plan, {3, 1}, order);
  CHECK(order == std::vector<std::uint32_t>{0});
  difficulty_order(plan, {3, 0}, order);
  CHECK(order.empty());
  plan.ik.reset();
  difficulty_order(plan, {2, 20}, order);
  std::vector<std::uint32_t> positions(20);
  std::iota(positions.begin(), positions.end(), 0u);
  CHECK(order == positions);
}
