// Properties of the replayed trajectories on the CPU reference (DESIGN.md s.1, the paper's s.4).
#include <cmath>
#include <random>

#include <catch2/catch.hpp>
#include <glm/geometric.hpp>
#include <glm/gtc/quaternion.hpp>

#include "massreach/backend.hpp"
#include "massreach/engine.hpp"
#include "massreach/plan.hpp"
#include "support.hpp"

using namespace massreach;

namespace {

std::mt19937_64& rng() {
  static std::mt19937_64 generator(42);
  return generator;
}

double uniform(double lo, double hi) {
  return std::uniform_real_distribution<double>(lo, hi)(rng());
}

glm::dvec3 random_point(double extent) {
  return test::random_point(rng(), extent);
}

glm::dquat random_rotation() {
  return test::random_rotation(rng());
}

// A wavy reach from a start hand to the object, in a random situation.
Demo random_demo(int frames) {
  Demo demo;
  demo.name = "demo";
  demo.shoulder = random_point(1.0);
  demo.object = {random_point(1.5), random_rotation()};
  const glm::dvec3 start = demo.shoulder + random_point(0.5);
  const glm::dvec3 wobble = random_point(0.2);
  for (int i = 0; i < frames; ++i) {
    const double s = i / double(frames - 1);
    demo.time.push_back(i / 120.0);
    demo.hand.push_back(start + (demo.object.position - start) * s +
                        wobble * std::sin(3.14159 * s));
  }
  return demo;
}

Situation random_situation() {
  return {{random_point(1.5), random_rotation()}, random_point(1.0), random_point(1.2)};
}

// Every replayed point of one clip, in double.
std::vector<glm::dvec3> replay(const RetargetPlan& plan, std::uint64_t clip) {
  std::vector<glm::dvec3> out;
  const Frame& frame = plan.target_frames[plan.target_of(clip)];
  const std::uint64_t first = plan.demo_first_point[plan.demo_of(clip)];
  for (std::uint32_t f = 0; f < plan.clip_frames(clip); ++f) {
    out.push_back(decode(frame, plan.local_points[first + f]));
  }
  return out;
}

double distance(const glm::dvec3& a, const glm::dvec3& b) {
  return glm::length(a - b);
}

}  // namespace

TEST_CASE("object-hand: every replayed clip starts exactly at the new hand", "[cpu][retarget]") {
  DemoSet demos;
  for (int d = 0; d < 5; ++d) demos.demos.push_back(random_demo(30 + 7 * d));
  std::vector<Situation> targets;
  for (int t = 0; t < 50; ++t) targets.push_back(random_situation());
  for (AxisMode axis : {AxisMode::Up, AxisMode::Object}) {
    const RetargetPlan plan =
        make_retarget_plan(demos, targets, {FrameKind::ObjectHand, axis, true});
    for (std::uint64_t c = 0; c < plan.clip_count(); ++c) {
      const auto path = replay(plan, c);
      CHECK(distance(path.front(), targets[plan.target_of(c)].hand) < 1e-12);
    }
  }
}

TEST_CASE("object-shoulder: the start depends on the target, so sequences have gaps",
          "[cpu][retarget]") {
  DemoSet demos;
  demos.demos.push_back(random_demo(40));
  std::vector<Situation> targets;
  for (int t = 0; t < 20; ++t) targets.push_back(random_situation());
  const RetargetPlan plan =
      make_retarget_plan(demos, targets, {FrameKind::ObjectShoulder, AxisMode::Up, true});
  int gaps = 0;
  for (std::uint64_t c = 0; c < plan.clip_count(); ++c) {
    if (distance(replay(plan, c).front(), targets[c].hand) > 0.01) ++gaps;
  }
  CHECK(gaps >= 18);
}

TEST_CASE("object-shoulder: a rigid motion of the situation moves the path rigidly",
          "[cpu][retarget]") {
  DemoSet demos;
  demos.demos.push_back(random_demo(60));
  for (AxisMode axis : {AxisMode::Up, AxisMode::Object}) {
    for (int trial = 0; trial < 20; ++trial) {
      // Rigid motions that keep `up`: a turn about +Y and any translation.
      const glm::dquat turn = glm::angleAxis(uniform(-3.0, 3.0), glm::dvec3(0, 1, 0));
      const glm::dvec3 shift = random_point(2.0);
      const auto move = [&](const glm::dvec3& p) { return turn * p + shift; };
      const Situation a = random_situation();
      const Situation b{
          {move(a.object.position), turn * a.object.orientation}, move(a.shoulder), move(a.hand)};
      const RetargetPlan plan =
          make_retarget_plan(demos, {a, b}, {FrameKind::ObjectShoulder, axis, true});
      const auto path_a = replay(plan, 0);
      const auto path_b = replay(plan, 1);
      for (std::size_t i = 0; i < path_a.size(); ++i) {
        CHECK(distance(move(path_a[i]), path_b[i]) < 1e-12);
      }
    }
  }
}

TEST_CASE("scaling follows the object distance, and --no-scale keeps the path's size",
          "[cpu][retarget]") {
  DemoSet demos;
  demos.demos.push_back(random_demo(50));
  const Situation near = random_situation();
  const double factor = 1.7;
  Situation far = near;
  far.shoulder = near.object.position + factor * (near.shoulder - near.object.position);
  for (bool scale : {true, false}) {
    const RetargetPlan plan =
        make_retarget_plan(demos, {near, far}, {FrameKind::ObjectShoulder, AxisMode::Up, scale});
    const auto a = replay(plan, 0);
    const auto b = replay(plan, 1);
    const glm::dvec3 o = near.object.position;
    const double expected = scale ? factor : 1.0;
    for (std::size_t i = 0; i < a.size(); ++i) {
      CHECK(distance(o + expected * (a[i] - o), b[i]) < 1e-12);
    }
  }
}

TEST_CASE("degenerate situations give finite output and flag the clip", "[cpu][retarget]") {
  DemoSet demos;
  demos.demos.push_back(random_demo(20));
  Situation on_object = random_situation();
  on_object.shoulder = on_object.object.position;
  Situation above = random_situation();
  above.shoulder = above.object.position + glm::dvec3(0, 0.8, 0);
  const Situation fine = random_situation();
  const RetargetPlan plan = make_retarget_plan(demos, {on_object, above, fine},
                                               {FrameKind::ObjectShoulder, AxisMode::Up, true});
  CHECK((plan.clip_flags(0) & kDegenerateDistance) != 0);
  CHECK((plan.clip_flags(1) & kDegenerateUp) != 0);
  CHECK(plan.clip_flags(2) == kFrameOk);
  for (std::uint64_t c = 0; c < 3; ++c) {
    for (const glm::dvec3& p : replay(plan, c)) {
      CHECK((std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z)));
    }
  }
}

TEST_CASE("the CPU backend returns the reference in clip order for any chunking",
          "[cpu][retarget]") {
  DemoSet demos;
  for (int d = 0; d < 4; ++d) demos.demos.push_back(random_demo(10 + 13 * d));
  std::vector<Situation> targets;
  for (int t = 0; t < 9; ++t) targets.push_back(random_situation());
  JobPlan plan;
  plan.retarget = make_retarget_plan(demos, targets, {FrameKind::ObjectHand, AxisMode::Up, true});
  const auto backend = make_cpu_backend(3);
  for (std::uint64_t max_points : {std::uint64_t{60}, std::uint64_t{200}, std::uint64_t{1} << 20}) {
    const auto chunks = plan_chunks(plan.retarget, max_points);
    std::uint64_t next_clip = 0;
    for (const ClipRange& range : chunks) {
      REQUIRE(range.first == next_clip);
      const ChunkResult result = backend->run(plan, range);
      std::uint64_t offset = 0;
      for (std::uint64_t c = range.first; c < range.first + range.count; ++c) {
        for (const glm::dvec3& p : replay(plan.retarget, c)) {
          for (int k = 0; k < 3; ++k) {
            REQUIRE(std::abs(result.hand[3 * offset + k] - p[k]) <= 1e-6);
          }
          ++offset;
        }
      }
      REQUIRE(offset * 3 == result.hand.size());
      next_clip += range.count;
    }
    CHECK(next_clip == plan.retarget.clip_count());
  }
}
