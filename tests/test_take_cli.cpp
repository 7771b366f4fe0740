// The massreach binary on takes: `segment` output, `retarget --demos TAKE.bvh` with IK on the
// take's own skeleton, and bad takes refused with exit code 2 and no output file.
#include <algorithm>
#include <filesystem>
#include <string>
#include <vector>

#include <catch2/catch.hpp>
#include <glm/geometric.hpp>
#include <nlohmann/json.hpp>

#include "massreach/ik.hpp"
#include "massreach/io.hpp"
#include "massreach/skeleton.hpp"
#include "support.hpp"

using namespace massreach;
using namespace massreach::test;
using Catch::Matchers::Contains;
namespace fs = std::filesystem;

namespace {

const fs::path kBoxing = kBvhDir / "Boxing_Toes.bvh";

// A take with the RightShoulder/RightElbow/RightWrist naming and `rows` as its motion lines, 100
// Hz.
std::string small_take(const std::string& frames_line, const std::string& rows) {
  return "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Zposition\n"
         " JOINT RightShoulder\n {\n  OFFSET -0.2 0.5 0\n  CHANNELS 1 Yrotation\n"
         "  JOINT RightElbow\n  {\n   OFFSET -0.3 0 0\n   CHANNELS 1 Yrotation\n"
         "   JOINT RightWrist\n   {\n    OFFSET -0.25 0 0\n    CHANNELS 1 Yrotation\n"
         "    End Site\n    {\n     OFFSET -0.1 0 0\n    }\n   }\n  }\n }\n}\nMOTION\n" +
         frames_line + "\nFrame Time: 0.01\n" + rows;
}

std::string still_rows(int count) {
  std::string rows;
  for (int i = 0; i < count; ++i) rows += "0 1 0 0 45 0\n";
  return rows;
}

}  // namespace

TEST_CASE("a segmented reach retargets with IK on the take's own skeleton, end to end",
          "[cpu][take]") {
  const TempDir dir;
  // The take's actor stands with its hips 0.92 m up, as in the take; the object sits in front of
  // its right shoulder (at about (-0.20, 1.45, 0) in the zero pose), 0.38 m away: within the
  // 0.49 m the arm reaches to the wrist.
  const glm::dvec3 object(-0.30, 1.25, 0.30);
  const Actor actor{{0.0, 0.92, 0.0}, {1.0, 0.0, 0.0, 0.0}};
  const fs::path targets = write_text(
      dir / "targets.json",
      targets_json(TargetSet{{Target{ObjectPose{object, {1, 0, 0, 0}}, {}, {}, actor}}}).dump());
  const fs::path out = dir / "out";
  const CliRun run =
      run_cli({"retarget", "--demos", kBoxing.string(), "--demos-units", "cm", "--skeleton",
               kBoxing.string(), "--skeleton-units", "0.01", "--targets", targets.string(), "--ik",
               "--backend", "cpu", "--bvh", "1", "--out", out.string()});
  INFO(run.output);
  REQUIRE(run.exit_code == 0);
  CHECK_THAT(run.output, Contains("10 demos x 1 targets -> 10 clips"));

  Skeleton skeleton = read_bvh(kBoxing).skeleton;
  scale_skeleton(skeleton, 0.01);
  const ChainModel chain = make_chain(skeleton, "test", "RightShoulder", "RightWrist");
  const glm::dvec3 first_joint =
      glm::dvec3(chain_base(chain, actor) * glm::dvec4(chain.dofs.front().offset, 1.0));
  const nlohmann::json clips = nlohmann::json::parse(read_text(out / "clips.json"));
  const NpyArray hand = read_npy(out / "hand.npy");
  const NpyArray status = read_npy(out / "ik_status.npy");
  const NpyArray error = read_npy(out / "ik_error.npy");
  REQUIRE(clips["job"]["clip_count"] == 10);
  std::size_t reachable = 0, converged = 0;
  for (std::size_t p = 0; p < status.bytes().size(); ++p) {
    const glm::dvec3 target(hand.floats()[3 * p], hand.floats()[3 * p + 1],
                            hand.floats()[3 * p + 2]);
    // Reachable: well inside the arm's reach from the shoulder joint.
    if (glm::distance(target, first_joint) > 0.97 * chain_reach(chain)) continue;
    ++reachable;
    INFO("frame " << p);
    // Converged, or held by the velocity bound where the replayed path moves faster than the arm
    // may (limit-bound: the box blocks, by its definition; never an iteration cap).
    const auto s = static_cast<IkStatus>(status.bytes()[p]);
    CHECK((s == IkStatus::Converged || s == IkStatus::LimitBound));
    if (s == IkStatus::Converged) {
      ++converged;
      CHECK(error.floats()[p] <= 1e-5f);
    }
  }
  CHECK(reachable >= status.bytes().size() * 9 / 10);
  CHECK(converged * 100 >= reachable * 99);
  // Object-hand replay ends on the target's object.
  const std::vector<ResultClip> result_clips = read_result_clips(out);
  const ResultClip& clip0 = result_clips.at(0);
  const std::size_t last = clip0.frame_offset + clip0.frame_count - 1;
  CHECK(glm::distance(glm::dvec3(hand.floats()[3 * last], hand.floats()[3 * last + 1],
                                 hand.floats()[3 * last + 2]),
                      object) < 1e-6);

  const AssimpView view = assimp_view(out / "bvh" / "clip_0.bvh");
  CHECK(view.nodes == static_cast<long>(skeleton.joints.size()));
  CHECK(view.animations == 1);
  CHECK(view.keys == static_cast<long>(clip0.frame_count));
}

TEST_CASE("segment writes one demo per reach; --objects gives their objects", "[cpu][take]") {
  const TempDir dir;
  const fs::path objects = write_text(
      dir / "objects.json",
      R"({"format": "massreach.targets/1", "targets": [{"object": {"position": [0, 1, 0.5]}}]})");
  const fs::path out = dir / "demos.json";
  const CliRun run = run_cli({"segment", kBoxing.string(), "--units", "cm", "--frames", "325:351",
                              "--objects", objects.string(), "--out", out.string(), "--profile",
                              (dir / "profile.csv").string()});
  INFO(run.output);
  REQUIRE(run.exit_code == 0);
  const DemoSet set = read_demos(out);
  REQUIRE(set.demos.size() == 1);
  CHECK(set.demos[0].name == "Boxing_Toes:325-351");
  CHECK(set.demos[0].object.position == glm::dvec3(0, 1, 0.5));
  const std::string profile = read_text(dir / "profile.csv");
  CHECK(profile.starts_with("frame,time,speed,extension,reach\n"));
  CHECK(std::count(profile.begin(), profile.end(), '\n') == 3069 + 1);
  CHECK_THAT(profile, Contains("\n325,3.250000,") && Contains("\n324,3.240000,"));
}

TEST_CASE("bad takes: the message, exit code 2, and no output file", "[cpu][take]") {
  const TempDir dir;
  const std::string moving = [] {
    // The elbow straightens from 90 to 0 degrees over frames 20..70: one reach.
    std::string rows;
    for (int f = 0; f < 100; ++f) {
      const double tau = std::clamp((f - 20) / 50.0, 0.0, 1.0);
      const double s = tau * tau * tau * (10 - 15 * tau + 6 * tau * tau);
      rows += "0 1 0 0 " + std::to_string(90.0 * (1.0 - s)) + " 0\n";
    }
    return rows;
  }();
  const std::string good = small_take("Frames: 100", moving);
  const fs::path good_file = write_text(dir / "good.bvh", good);
  struct Case {
    std::string name;
    std::string take;  // the file's text; empty: the good take
    std::vector<std::string> options;
    std::string message;
  };
  std::string no_arm = good;
  for (const char* joint : {"RightShoulder", "RightElbow", "RightWrist"}) {
    no_arm.replace(no_arm.find(joint), std::string(joint).size(), std::string("Spine") + joint[5]);
  }
  std::string nan_take = good;
  nan_take.replace(nan_take.find("0 1 0 0 90.000000 0\n"), 20, "0 1 0 0 nan 0\n");
  const std::vector<Case> cases = {
      {"no known arm",
       no_arm,
       {},
       "no known right-arm joint names; give --shoulder and --effector"},
      {"unknown effector",
       "",
       {"--effector", "LeftHand"},
       "no effector joint \"LeftHand\" (the take's arm joints: RightShoulder, RightElbow, "
       "RightWrist, RightWrist_end)"},
      {"shoulder below the effector",
       "",
       {"--shoulder", "RightWrist", "--effector", "RightElbow"},
       "shoulder \"RightWrist\" is not an ancestor of effector \"RightElbow\""},
      {"fewer rows than Frames:",
       small_take("Frames: 120", moving),
       {},
       "Frames: claims 120 frames but the file holds 100"},
      {"a short row",
       small_take("Frames: 2", "0 1 0 0 0 0\n0 1 0 0 0\n"),
       {},
       "line 30: frame 1 has 5 values, expected 6"},
      {"NaN", nan_take, {}, "line 29: value \"nan\" for frame 0 is not finite"},
      {"a still take",
       small_take("Frames: 50", still_rows(50)),
       {},
       "segmentation: no reach found: no speed peak reaches --min-peak-speed 0.5 m/s"},
      {"every candidate rejected",
       "",
       {"--min-extension", "0.5"},
       "no reach found: 1 candidate(s) rejected: 0 shorter than --min-duration 0.15 s, 0 with a "
       "path below --min-path 0.15 m, 1 extending the arm less than --min-extension 0.5 m"},
      {"frames past the end",
       "",
       {"--frames", "50:100"},
       "frames 50:100 are not a range of at least 2 of the take's 100 frames"},
      {"bad --frames", "", {"--frames", "9"}, "--frames: 9: expected A:B"},
      {"bad --units", "", {"--units", "yards"}, "--units: yards: expected metres per unit"},
      {"bad rule", "", {"--start-fraction", "2"}, "--start-fraction: 2: expected a fraction"},
      {"objects for another count",
       "",
       {"--objects", (dir / "two.json").string()},
       "two.json: targets: 2 objects given for the 1 reach(es) found in"},
      {"unknown shoulder", "", {"--shoulder", "X"}, "no shoulder joint \"X\""},
      {"no such take", "-", {}, "cannot open the file"},
  };
  write_text(dir / "two.json", R"({"format": "massreach.targets/1", "targets": [
      {"object": {"position": [0, 1, 0.5]}}, {"object": {"position": [0, 1, 0.6]}}]})");
  for (const Case& c : cases) {
    INFO(c.name);
    const fs::path take = c.take.empty()  ? good_file
                          : c.take == "-" ? dir / "absent.bvh"
                                          : write_text(dir / "bad.bvh", c.take);
    const fs::path out = dir / "demos.json";
    std::vector<std::string> args{"segment", take.string(), "--out", out.string()};
    args.insert(args.end(), c.options.begin(), c.options.end());
    const CliRun run = run_cli(args);
    CHECK(run.exit_code == 2);
    CHECK_THAT(run.output, Contains(c.message));
    CHECK_FALSE(fs::exists(out));
    CHECK_FALSE(fs::exists(dir / "demos.json.partial"));
  }
  // The good take itself passes: the table's failures are the cases', not the take's.
  const CliRun ok = run_cli({"segment", good_file.string(), "--out", (dir / "ok.json").string()});
  INFO(ok.output);
  CHECK(ok.exit_code == 0);
  CHECK(read_demos(dir / "ok.json").demos.size() == 1);
  // retarget refuses a bad take the same way, before any result exists.
  const fs::path targets = write_text(
      dir / "targets.json",
      R"({"format": "massreach.targets/1", "targets": [{"object": {"position": [0, 1, 0.5]}}]})");
  const CliRun bad =
      run_cli({"retarget", "--demos", write_text(dir / "bad.bvh", no_arm).string(), "--targets",
               targets.string(), "--backend", "cpu", "--out", (dir / "result").string()});
  CHECK(bad.exit_code == 2);
  CHECK_THAT(bad.output, Contains("no known right-arm joint names"));
  CHECK_FALSE(fs::exists(dir / "result"));
}
