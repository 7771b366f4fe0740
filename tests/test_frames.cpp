// The coordinate systems of DESIGN.md s.1 on the CPU reference.
#include <cmath>
#include <random>

#include <catch2/catch.hpp>
#include <glm/geometric.hpp>
#include <glm/gtc/quaternion.hpp>

#include "massreach/frames.hpp"
#include "support.hpp"

using namespace massreach;
using massreach::test::random_point;
using massreach::test::random_rotation;

namespace {

double max_abs(const glm::dvec3& v) {
  return std::max({std::abs(v.x), std::abs(v.y), std::abs(v.z)});
}

}  // namespace

TEST_CASE("eq. (1) gives an orthonormal basis with z towards the anchor", "[cpu][frames]") {
  std::mt19937_64 rng(1);
  for (int i = 0; i < 1000; ++i) {
    const ObjectPose object{random_point(rng, 3.0), random_rotation(rng)};
    const glm::dvec3 anchor = random_point(rng, 3.0);
    for (AxisMode axis : {AxisMode::Up, AxisMode::Object}) {
      const Frame f = build_frame(object, anchor, {0, 1, 0}, axis, true);
      REQUIRE(f.flags == kFrameOk);
      const glm::dvec3 x = f.basis[0], y = f.basis[1], z = f.basis[2];
      CHECK(max_abs(z - glm::normalize(anchor - object.position)) < 1e-12);
      CHECK(std::abs(glm::dot(x, y)) < 1e-12);
      CHECK(std::abs(glm::dot(x, z)) < 1e-12);
      CHECK(std::abs(glm::length(x) - 1.0) < 1e-12);
      CHECK(max_abs(glm::cross(x, z) - y) < 1e-12);  // eq. (1): y = x cross z
      CHECK(std::abs(f.scale - glm::length(anchor - object.position)) < 1e-12);
      if (axis == AxisMode::Up) {
        CHECK(std::abs(glm::dot(x, glm::dvec3(0, 1, 0))) < 1e-12);  // x = z cross up
      } else {
        const glm::dvec3 object_y = object.orientation * glm::dvec3(0, 1, 0);
        CHECK(glm::dot(y, object_y) > 0.0);
        CHECK(std::abs(glm::dot(x, object_y)) < 1e-12);
      }
    }
  }
}

TEST_CASE("encode then decode in the same situation returns the input", "[cpu][frames]") {
  std::mt19937_64 rng(2);
  for (int i = 0; i < 1000; ++i) {
    const ObjectPose object{random_point(rng, 3.0), random_rotation(rng)};
    const Frame f =
        build_frame(object, random_point(rng, 3.0), {0, 1, 0}, AxisMode::Up, i % 2 == 0);
    const glm::dvec3 p = random_point(rng, 3.0);
    CHECK(max_abs(decode(f, encode(f, p)) - p) < 1e-12);
  }
}

TEST_CASE("degenerate anchors give finite frames and a flag", "[cpu][frames]") {
  const ObjectPose object{{0.5, 1.0, 0.2}, glm::dquat(1, 0, 0, 0)};
  SECTION("anchor at the object") {
    const Frame f = build_frame(object, object.position, {0, 1, 0}, AxisMode::Up, true);
    CHECK((f.flags & kDegenerateDistance) != 0);
    CHECK(f.scale == 1.0);
    CHECK(std::isfinite(glm::determinant(f.basis)));
    CHECK(std::abs(std::abs(glm::determinant(f.basis)) - 1.0) < 1e-12);
  }
  SECTION("anchor straight above and below the object") {
    for (double dy : {1.0, -0.7}) {
      const Frame f = build_frame(object, object.position + glm::dvec3(0, dy, 0), {0, 1, 0},
                                  AxisMode::Up, true);
      CHECK(f.flags == kDegenerateUp);
      CHECK(std::abs(std::abs(glm::determinant(f.basis)) - 1.0) < 1e-12);
      const glm::dvec3 p{0.3, -0.2, 0.9};
      CHECK(max_abs(decode(f, encode(f, p)) - p) < 1e-12);
    }
  }
  SECTION("object axis parallel to z falls back to up") {
    const Frame f = build_frame(object, object.position + glm::dvec3(0, 2, 0), {0, 1, 0},
                                AxisMode::Object, true);
    CHECK((f.flags & kDegenerateObjectAxis) != 0);
    CHECK((f.flags & kDegenerateUp) != 0);
    CHECK(std::abs(std::abs(glm::determinant(f.basis)) - 1.0) < 1e-12);
  }
}

TEST_CASE("the orientation frame change is a proper rotation, R_target R_demo^T",
          "[cpu][frames][orientation]") {
  std::mt19937_64 rng(7);
  for (int i = 0; i < 500; ++i) {
    for (AxisMode axis : {AxisMode::Up, AxisMode::Object}) {
      const Frame demo = build_frame({random_point(rng, 3.0), random_rotation(rng)},
                                     random_point(rng, 3.0), {0, 1, 0}, axis, true);
      const Frame target = build_frame({random_point(rng, 3.0), random_rotation(rng)},
                                       random_point(rng, 3.0), {0, 1, 0}, axis, true);
      // Both bases are left-handed, so their product is a rotation.
      CHECK(glm::determinant(demo.basis) == Approx(-1.0).margin(1e-12));
      CHECK(glm::determinant(target.basis) == Approx(-1.0).margin(1e-12));
      const glm::dmat3 change = target.basis * glm::transpose(demo.basis);
      CHECK(glm::determinant(change) == Approx(1.0).margin(1e-12));
      // The hand's orientation turns as its path does: a direction carried by the hand maps as a
      // direction of the path.
      const glm::dquat hand = random_rotation(rng);
      const glm::dquat mapped = decode_orientation(target, encode_orientation(demo, hand));
      const glm::dmat3 expected = change * glm::mat3_cast(hand);
      const glm::dmat3 got = glm::mat3_cast(mapped);
      for (int c = 0; c < 3; ++c) CHECK(max_abs(got[c] - expected[c]) < 1e-12);
      const glm::dvec3 step = random_point(rng, 1.0);
      const glm::dvec3 p = random_point(rng, 2.0);
      const glm::dvec3 path_step =
          decode(target, encode(demo, p + step)) - decode(target, encode(demo, p));
      CHECK(max_abs(path_step / (target.scale / demo.scale) - change * step) < 1e-9);
    }
  }
}
