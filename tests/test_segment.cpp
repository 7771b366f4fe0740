// Reach segmentation: synthetic takes whose reaches are known by construction, noise, each rule,
// and the right-arm extensions of the installed Boxing_Toes take.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include <catch2/catch.hpp>
#include <glm/geometric.hpp>

#include "massreach/error.hpp"
#include "massreach/skeleton.hpp"
#include "massreach/take.hpp"
#include "support.hpp"

using namespace massreach;
using namespace massreach::test;
using Catch::Matchers::Contains;
namespace fs = std::filesystem;

namespace {

constexpr double kPi = 3.14159265358979323846;

// Minimum-jerk blend from 0 to 1 over [0, 1] (Flash & Hogan 1985).
double min_jerk(double tau) {
  tau = std::clamp(tau, 0.0, 1.0);
  return tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
}

// A 100 Hz take in metres with the RightShoulder/RightElbow/RightWrist naming: upper arm 0.30 m,
// forearm 0.25 m along -X. The elbow angle (about Y) follows `elbow_degrees`, one per frame; the
// hips jitter by up to `noise` metres per frame (uniform, fixed seed).
std::string arm_take(const std::vector<double>& elbow_degrees, double noise = 0.0) {
  std::string text =
      "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition "
      "Zrotation Xrotation Yrotation\n JOINT RightShoulder\n {\n  OFFSET -0.2 0.5 0\n  CHANNELS 3 "
      "Zrotation Xrotation Yrotation\n  JOINT RightElbow\n  {\n   OFFSET -0.3 0 0\n   CHANNELS 3 "
      "Zrotation Xrotation Yrotation\n   JOINT RightWrist\n   {\n    OFFSET -0.25 0 0\n    "
      "CHANNELS 3 Zrotation Xrotation Yrotation\n    End Site\n    {\n     OFFSET -0.1 0 0\n    }\n"
      "   }\n  }\n }\n}\nMOTION\nFrames: ";
  text += std::to_string(elbow_degrees.size());
  text += "\nFrame Time: 0.01\n";
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> jitter(-noise, noise);
  for (const double angle : elbow_degrees) {
    const double x = jitter(rng), y = 1.0 + jitter(rng), z = jitter(rng);
    text += std::to_string(x) + " " + std::to_string(y) + " " + std::to_string(z) +
            " 0 0 0 0 0 0 0 0 " + std::to_string(angle) + " 0 0 0\n";
  }
  return text;
}

// Rest bent at 90 degrees for 20 frames; extend to straight over frames 20..70; hold; bend back
// over 100..150 (a retraction); hold; extend again over 200..250; hold to frame 299.
std::vector<double> two_reaches() {
  std::vector<double> angle(300, 90.0);
  for (std::size_t f = 0; f < angle.size(); ++f) {
    const double t = static_cast<double>(f);
    if (f >= 20 && f < 100) angle[f] = 90.0 * (1.0 - min_jerk((t - 20.0) / 50.0));
    if (f >= 100 && f < 200) angle[f] = 90.0 * min_jerk((t - 100.0) / 50.0);
    if (f >= 200) angle[f] = 90.0 * (1.0 - min_jerk((t - 200.0) / 50.0));
  }
  return angle;
}

std::vector<FrameRange> segment(const fs::path& file, const SegmentRules& rules = {}) {
  const TakeSamples samples = sample_take(read_bvh(file), file.string(), {});
  return segment_reaches(segment_profile(samples, rules), samples.frame_time, rules, file.string());
}

// The two extensions of two_reaches(): a minimum-jerk speed passes 15% of its peak at 11% of the
// movement (frame 25.5, a little earlier after smoothing) and is zero from frame 70 on, where
// smoothing (sigma 4 frames) leaves a tail of up to 3 sigma.
void check_two_extensions(const std::vector<FrameRange>& reaches) {
  REQUIRE(reaches.size() == 2);
  CHECK(reaches[0].first >= 18);
  CHECK(reaches[0].first <= 27);
  CHECK(reaches[0].last >= 68);
  CHECK(reaches[0].last <= 84);
  CHECK(reaches[1].first >= 198);
  CHECK(reaches[1].first <= 207);
  CHECK(reaches[1].last >= 248);
  CHECK(reaches[1].last <= 264);
}

}  // namespace

TEST_CASE("segmentation finds the extensions of a synthetic take and not its retraction",
          "[cpu][segment]") {
  const TempDir dir;
  const fs::path file = write_text(dir / "arm.bvh", arm_take(two_reaches()));
  check_two_extensions(segment(file));

  SECTION("with noise on the path, smoothing keeps the same two") {
    const fs::path noisy = write_text(dir / "noisy.bvh", arm_take(two_reaches(), 0.001));
    check_two_extensions(segment(noisy));
  }
  SECTION("the retraction is the candidate --min-extension rejects") {
    SegmentRules rules;
    rules.min_extension = -1.0;
    const std::vector<FrameRange> all = segment(file, rules);
    REQUIRE(all.size() == 3);
    CHECK(all[1].first >= 98);
    CHECK(all[1].last <= 164);
  }
  SECTION("when every candidate fails, the message counts them per rule") {
    SegmentRules rules;
    rules.min_duration = 1.0;
    CHECK_THROWS_WITH(segment(file, rules),
                      Contains("segmentation: no reach found: 3 candidate(s) rejected: 3 shorter "
                               "than --min-duration 1 s"));
    rules = {};
    rules.min_path = 1.0;  // each movement's wrist arc is 0.25 m x pi/2 = 0.39 m
    CHECK_THROWS_WITH(segment(file, rules), Contains("3 with a path below --min-path 1 m"));
    rules = {};
    rules.min_displacement = 0.5;
    CHECK_THROWS_WITH(segment(file, rules),
                      Contains("1 extending the arm less than --min-extension 0.1 m, 2 moving "
                               "less than --min-displacement 0.5 m"));
    rules = {};
    rules.min_peak_speed = 5.0;  // minimum-jerk peak: 1.875 x 0.39 m / 0.5 s = 1.5 m/s
    CHECK_THROWS_WITH(
        segment(file, rules),
        Contains("no speed peak reaches --min-peak-speed 5 m/s (the fastest is 1.37 m/s)"));
  }
  SECTION("rules outside their range are refused by name") {
    SegmentRules rules;
    rules.start_fraction = 1.5;
    CHECK_THROWS_AS(segment(file, rules), InputError);
    CHECK_THROWS_WITH(segment(file, rules), Contains("--start-fraction"));
    rules = {};
    rules.smoothing = std::nan("");
    CHECK_THROWS_WITH(segment(file, rules), Contains("--smoothing"));
  }
}

TEST_CASE("a still take has no reach", "[cpu][segment]") {
  const TempDir dir;
  const fs::path file = write_text(dir / "still.bvh", arm_take(std::vector<double>(100, 45.0)));
  CHECK_THROWS_WITH(segment(file), Contains("no speed peak reaches --min-peak-speed"));
}

// Read from its profiles (docs/segments.png; README, "Takes"): the right wrist comes to within
// 0.45 m of the shoulder (arm length 0.49 m) from a bent arm (< 0.30 m) at frames 351, 518, 549,
// 654, 998, 1254 and 1424: seven fast straight-arm punches, each starting (where its speed rises)
// with the wrist less than 0.35 m from the shoulder. Six are reaches under the default
// rules; the one ending at 1254 is a hook that swings the wrist past the shoulder (0.40 m, down
// to 0.25 m, out to 0.48 m), so its net extension is +0.07 m, under --min-extension 0.10 m. Four
// more movements gain 0.10 to 0.20 m of extension without straightening the arm (ends near frames
// 900, 1099, 1206, 2158): reaches by the rules, ten in all.
TEST_CASE("segmentation of Boxing_Toes finds its right-arm extensions", "[cpu][segment]") {
  TakeJoints joints;
  joints.metres_per_unit = 0.01;
  const fs::path file = kBvhDir / "Boxing_Toes.bvh";
  const TakeSamples samples = sample_take(read_bvh(file), file.string(), joints);
  const SegmentRules rules;
  const std::vector<FrameRange> reaches =
      segment_reaches(segment_profile(samples, rules), samples.frame_time, rules, file.string());
  REQUIRE(reaches.size() == 10);

  const auto extension = [&](std::uint64_t f) {
    return glm::distance(samples.effector[f], samples.shoulder[f]);
  };
  const auto reach_ending_near = [&](std::uint64_t frame) -> const FrameRange* {
    for (const FrameRange& r : reaches) {
      if (r.last + 3 >= frame && r.last <= frame + 3) return &r;
    }
    return nullptr;
  };
  for (const std::uint64_t punch : {351, 518, 549, 654, 998, 1424}) {
    INFO("full extension at frame " << punch);
    const FrameRange* r = reach_ending_near(punch);
    REQUIRE(r != nullptr);
    // A punch lasts 0.15 to 0.35 s: from the bent arm to the straight one.
    CHECK(r->last - r->first >= 15);
    CHECK(r->last - r->first <= 35);
    CHECK(extension(r->first) < 0.35);
    CHECK(extension(r->last) > 0.45);
  }
  CHECK(reach_ending_near(1254) == nullptr);
  for (const std::uint64_t partial : {900, 1099, 1206, 2158}) {
    INFO("partial extension ending near frame " << partial);
    const FrameRange* r = reach_ending_near(partial);
    REQUIRE(r != nullptr);
    CHECK(extension(r->last) - extension(r->first) > 0.09);
    CHECK(extension(r->last) < 0.45);
  }
  for (std::size_t i = 1; i < reaches.size(); ++i) CHECK(reaches[i - 1].last < reaches[i].first);
}
