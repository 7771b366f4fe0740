// The paper's experiment (Figure 2): the path-shape measure on known transforms, and
// `massreach experiment figure2` on Vulkan with its metrics checked against its own arrays and the
// figure checked as a PNG.
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <catch2/catch.hpp>
#include <glm/geometric.hpp>
#include <glm/gtc/quaternion.hpp>
#include <glm/trigonometric.hpp>
#include <nlohmann/json.hpp>

#include "massreach/defaults.hpp"
#include "massreach/error.hpp"
#include "massreach/experiment.hpp"
#include "massreach/io.hpp"
#include "massreach/take.hpp"
#include "support.hpp"

using namespace massreach;
using namespace massreach::test;
using Catch::Matchers::Contains;
namespace fs = std::filesystem;

namespace {

std::uint32_t crc32(const std::string& bytes, std::size_t begin, std::size_t end) {
  std::uint32_t crc = 0xFFFFFFFFu;
  for (std::size_t i = begin; i < end; ++i) {
    crc ^= static_cast<unsigned char>(bytes[i]);
    for (int k = 0; k < 8; ++k) crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
  }
  return ~crc;
}

std::uint32_t big_endian(const std::string& bytes, std::size_t at) {
  std::uint32_t v = 0;
  for (int k = 0; k < 4; ++k) v = (v << 8) | static_cast<unsigned char>(bytes[at + k]);
  return v;
}

struct PngInfo {
  std::uint32_t width = 0, height = 0;
  std::size_t chunks = 0;
};

// Walks the PNG's chunks (PNG spec s.5): signature, IHDR first, every CRC right, IEND last.
PngInfo check_png(const fs::path& path) {
  const std::string png = read_text(path);
  REQUIRE(png.size() > 8);
  REQUIRE(png.compare(0, 8, "\x89PNG\r\n\x1a\n") == 0);
  PngInfo info;
  std::size_t at = 8;
  std::string type;
  while (at + 12 <= png.size()) {
    const std::uint32_t length = big_endian(png, at);
    REQUIRE(at + 12 + length <= png.size());
    type = png.substr(at + 4, 4);
    if (info.chunks == 0) {
      REQUIRE(type == "IHDR");
      info.width = big_endian(png, at + 8);
      info.height = big_endian(png, at + 12);
    }
    CHECK(crc32(png, at + 4, at + 8 + length) == big_endian(png, at + 8 + length));
    ++info.chunks;
    at += 12 + length;
    if (type == "IEND") break;
  }
  CHECK(type == "IEND");
  CHECK(at == png.size());
  return info;
}

std::vector<glm::dvec3> curve(int n) {
  std::vector<glm::dvec3> p;
  for (int i = 0; i < n; ++i) {
    const double s = i / (n - 1.0);
    p.push_back({s, 0.3 * std::sin(3.0 * s), 0.1 * s * s});
  }
  return p;
}

bool have_matplotlib() {
  return run_shell("/usr/bin/python3 -c 'import matplotlib, numpy'").status == 0;
}

}  // namespace

TEST_CASE("path shape: position, scale and rotation removed, rotation reported",
          "[cpu][experiment]") {
  const std::vector<glm::dvec3> reference = curve(60);
  const glm::dquat rotation =
      glm::angleAxis(glm::radians(40.0), glm::normalize(glm::dvec3(1, 2, 3)));
  std::vector<glm::dvec3> copy;
  for (const glm::dvec3& p : reference)
    copy.push_back(glm::dvec3(0.3, -1, 2) + 2.5 * (rotation * p));

  const PathShape same = compare_path_shape(reference, reference);
  CHECK(same.normalised_rms < 1e-12);
  CHECK(same.procrustes_rms < 1e-6);
  CHECK(same.rotation_deg < 1e-4);

  const PathShape rotated = compare_path_shape(copy, reference);
  CHECK(rotated.procrustes_rms < 1e-6);
  CHECK(rotated.rotation_deg == Approx(40.0).margin(1e-6));
  CHECK(rotated.normalised_rms > 0.3);  // the orientation counts before the rotation is removed

  // Only moved and scaled: nothing left to remove.
  std::vector<glm::dvec3> moved;
  for (const glm::dvec3& p : reference) moved.push_back(glm::dvec3(5, 0, 1) + 0.1 * p);
  CHECK(compare_path_shape(moved, reference).normalised_rms < 1e-12);

  // A straight line is not the curve, however it is turned.
  std::vector<glm::dvec3> line;
  for (int i = 0; i < 60; ++i) line.push_back({i / 59.0, 0.0, 0.0});
  CHECK(compare_path_shape(line, reference).procrustes_rms > 0.1);

  CHECK_THROWS_AS(compare_path_shape(line, curve(59)), Error);
}

TEST_CASE("the experiment's demonstration is the take's reach that reaches out farthest",
          "[cpu][experiment]") {
  const Figure2Setup setup = figure2_setup();
  REQUIRE(setup.from_take);  // CI installs the take (assimp-testmodels)
  CHECK(setup.take_file == (kBvhDir / "Boxing_Toes.bvh").string());
  CHECK(setup.fallback.empty());

  // The rule, from the segmentation's own output: the largest gain in shoulder-to-hand distance.
  TakeOptions take;
  take.joints.metres_per_unit = 0.01;
  const DemoSet reaches = read_take_demos(kBvhDir / "Boxing_Toes.bvh", take);
  REQUIRE(reaches.demos.size() == setup.reaches_found);
  std::size_t best = 0;
  const auto gain = [](const Demo& d) {
    return glm::length(d.hand.back() - d.shoulder) - glm::length(d.hand.front() - d.shoulder);
  };
  for (std::size_t r = 0; r < reaches.demos.size(); ++r) {
    if (gain(reaches.demos[r]) > gain(reaches.demos[best])) best = r;
  }
  REQUIRE(setup.demos.demos.size() == 1);
  const Demo& demo = setup.demos.demos[0];
  CHECK(setup.reach_index == best);
  CHECK(demo.name == reaches.demos[best].name);
  CHECK(demo.hand == reaches.demos[best].hand);
  CHECK(setup.extension == Approx(gain(demo)));
  CHECK(setup.extension > 0.3);  // a real reach, not a twitch

  // Placed on the virtual human: a turned and scaled copy about its shoulder, its object within
  // the arm's reach.
  REQUIRE(setup.placed_hand.size() == demo.hand.size());
  CHECK(compare_path_shape(setup.placed_hand, demo.hand).procrustes_rms < 1e-9);
  for (std::size_t i = 1; i < demo.hand.size(); ++i) {
    CHECK(
        glm::length(setup.placed_hand[i] - setup.placed_hand[i - 1]) ==
        Approx(setup.placement_scale * glm::length(demo.hand[i] - demo.hand[i - 1])).margin(1e-12));
  }
  const double object_distance = glm::length(setup.placed_object - setup.shoulder);
  CHECK(object_distance ==
        Approx(setup.placement_scale * glm::length(demo.object.position - demo.shoulder)));
  CHECK(object_distance <= kFigure2MaxReach * setup.arm_length + 1e-9);

  // The four objects: around the demonstrated one, at its distance from the shoulder, turned
  // sideways and up/down by the stated angles.
  REQUIRE(setup.objects.size() == 4);
  const glm::dvec3 home = setup.placed_object - setup.shoulder;
  const auto degrees_between = [](const glm::dvec3& a, const glm::dvec3& b) {
    return glm::degrees(std::acos(glm::dot(glm::normalize(a), glm::normalize(b))));
  };
  const auto level = [](glm::dvec3 v) { return glm::dvec3(v.x, 0.0, v.z); };
  for (std::size_t t = 0; t < 4; ++t) {
    CAPTURE(t);
    const glm::dvec3 to = setup.objects[t] - setup.shoulder;
    CHECK(glm::length(to) == Approx(object_distance));
    if (t % 2 == 0) {  // about the up axis: the same height, the heading turned
      CHECK(to.y == Approx(home.y));
      CHECK(degrees_between(level(to), level(home)) == Approx(kFigure2SideTurnDeg));
    } else {  // about the level axis across the direction: straight up or down
      CHECK(degrees_between(to, home) == Approx(kFigure2LiftDeg));
      CHECK(degrees_between(level(to), level(home)) < 1e-4);
    }
  }
  // Side turns stay level with the demonstrated object, lifts go up then down.
  CHECK(setup.objects[0].y == Approx(setup.objects[2].y));
  CHECK(setup.objects[1].y > setup.placed_object.y);
  CHECK(setup.objects[3].y < setup.placed_object.y);
}

TEST_CASE("without the take the experiment says so and runs the built-in reach",
          "[cpu][experiment]") {
  const TempDir dir;
  const fs::path absent = dir / "no-such-take.bvh";
  const Figure2Setup setup = figure2_setup({absent, 0.01, false});
  CHECK_FALSE(setup.from_take);
  CHECK_THAT(setup.fallback, Contains(absent.string()));
  REQUIRE(setup.demos.demos.size() == 1);
  CHECK(setup.demos.demos[0].hand == default_demos().demos[0].hand);
  CHECK_THROWS_AS(figure2_setup({absent, 0.01, true}), InputError);

  const auto cpu = make_cpu_backend(1);
  run_figure2(setup, *cpu, dir / "fig", [](const fs::path&) {});
  const nlohmann::json metrics = nlohmann::json::parse(read_text(dir / "fig" / "metrics.json"));
  CHECK(metrics["demo"]["kind"] == "built-in");
  CHECK_THAT(metrics["demo"]["source"]["fallback"].get<std::string>(), Contains(absent.string()));
  CHECK(metrics["demo"]["source"]["take"].is_null());

  // Named on the command line, a missing take is bad input: exit 2, nothing written.
  const CliRun run = run_cli({"experiment", "figure2", "--take", absent.string(), "--backend",
                              "cpu", "--out", (dir / "cli").string()});
  CHECK(run.exit_code == 2);
  CHECK_THAT(run.output, Contains(absent.string()) && Contains("no such take"));
  CHECK_FALSE(fs::exists(dir / "cli"));
}

TEST_CASE("massreach experiment figure2 on Vulkan: metrics, arrays and the figure agree",
          "[gpu][experiment]") {
  const TempDir dir;
  const fs::path out = dir / "figure2";
  const CliRun run = run_cli({"experiment", "figure2", "--out", out.string()});
  INFO(run.output);
  REQUIRE(run.exit_code == 0);
  CHECK_THAT(run.output, Contains("backend:  vulkan"));
  CHECK_THAT(run.output, Contains("demo:     Boxing_Toes:"));

  const nlohmann::json metrics = nlohmann::json::parse(read_text(out / "metrics.json"));
  const auto vec = [](const nlohmann::json& v) {
    return glm::dvec3(v[0].get<double>(), v[1].get<double>(), v[2].get<double>());
  };
  const Figure2Setup setup = figure2_setup();
  const glm::dvec3 start_hand = vec(metrics["virtual_human"]["hand"]);
  CHECK(glm::length(start_hand - setup.rest_hand) < 1e-12);
  CHECK(metrics["demo"]["kind"] == "take");
  CHECK(metrics["demo"]["name"] == setup.demos.demos[0].name);
  CHECK(metrics["demo"]["source"]["frames"][0] == setup.demos.demos[0].source->first_frame);
  REQUIRE(metrics["objects"].size() == 4);

  const NpyArray demo = read_npy(out / "demo.npy");
  REQUIRE(demo.shape == std::vector<std::uint64_t>{setup.placed_hand.size(), 3});
  for (std::size_t i = 0; i < setup.placed_hand.size(); ++i) {
    const float* p = demo.floats().data() + 3 * i;
    CHECK(glm::length(glm::dvec3(p[0], p[1], p[2]) - setup.placed_hand[i]) < 1e-6);
  }
  for (const char* frame : {"object-shoulder", "object-hand"}) {
    CAPTURE(frame);
    const nlohmann::json& f = metrics["frames"][frame];
    const NpyArray hand = read_npy(out / frame / "hand.npy");
    REQUIRE(f["replays"].size() == 4);
    // The GPU's IK agrees with the CPU reference on this job.
    CHECK(f["verify"]["clips"] == 4);
    CHECK(f["verify"]["hand_max"].get<double>() < 1e-5);
    for (std::size_t t = 0; t < 4; ++t) {
      CAPTURE(t);
      const nlohmann::json& r = f["replays"][t];
      const std::uint64_t first = r["frame_offset"];
      const std::uint64_t count = r["frames"];
      REQUIRE(count == demo.shape[0]);
      const auto at = [&](std::uint64_t i) {
        const float* p = hand.floats().data() + 3 * (first + i);
        return glm::dvec3(p[0], p[1], p[2]);
      };
      CHECK(glm::length(vec(r["object"]) - setup.objects[t]) < 1e-12);
      // Each replay ends at its object before IK; the metrics say what the arrays say.
      const double end = glm::length(at(count - 1) - setup.objects[t]);
      CHECK(end < 1e-4);
      CHECK(r["end_error"].get<double>() == Approx(end).margin(1e-9));
      const double gap = glm::length(at(0) - start_hand);
      CHECK(r["start_gap"].get<double>() == Approx(gap).margin(1e-9));
      if (std::string(frame) == "object-hand") {
        CHECK(gap < 1e-6);  // starts at the hand, to float precision
      } else {
        CHECK(gap > 0.01);  // starts where the frame puts it
      }
      // Both frames replay a rotated, scaled and moved copy of the demonstration (eq. 1 with
      // scaling): Procrustes distance 0 to float precision. The measure is reported for both.
      CHECK(r["shape"]["procrustes_rms"].get<double>() < 1e-4);
      // Under object-shoulder the copy is turned about the shoulder by exactly the angle the
      // object moved through (the frame turns with the shoulder-object line).
      if (std::string(frame) == "object-shoulder") {
        CHECK(r["shape"]["rotation_deg"].get<double>() ==
              Approx(t % 2 == 0 ? kFigure2SideTurnDeg : kFigure2LiftDeg).margin(0.01));
      }
      CHECK(r["shape"]["normalised_rms"].get<double>() >= 0.0);
      CHECK(r["ik_shape"]["procrustes_rms"].get<double>() >= 0.0);
      CHECK(r["ik_end_error"].get<double>() >= 0.0);
    }
  }

  // What README concludes about the paper's "faithful" object-shoulder replays: the same shape
  // under both frames, but object-shoulder keeps the demonstration's orientation better at every
  // object position of this setup.
  for (std::size_t t = 0; t < 4; ++t) {
    CAPTURE(t);
    CHECK(metrics["frames"]["object-shoulder"]["replays"][t]["shape"]["normalised_rms"]
              .get<double>() <
          metrics["frames"]["object-hand"]["replays"][t]["shape"]["normalised_rms"].get<double>());
  }

  if (have_matplotlib()) {
    CHECK_THAT(run.output, Contains("figure2.png"));
    const PngInfo png = check_png(out / "figure2.png");
    CHECK(png.width >= 800);
    CHECK(png.height >= 400);
  } else {
    CHECK_THAT(run.output, Contains("plot_figure2.py"));
    CHECK_FALSE(fs::exists(out / "figure2.png"));
  }
}
