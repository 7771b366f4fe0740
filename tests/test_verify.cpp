// Verification (include/massreach/verify.hpp): the independent reference, the rules that hold on
// any job, verify DIR and compare on altered results, and consistent situations.
#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <random>
#include <regex>
#include <utility>

#include <catch2/catch.hpp>
#include <glm/geometric.hpp>
#include <glm/gtc/quaternion.hpp>
#include <nlohmann/json.hpp>

#include "massreach/backend.hpp"
#include "massreach/defaults.hpp"
#include "massreach/engine.hpp"
#include "massreach/io.hpp"
#include "massreach/reference.hpp"
#include "massreach/verify.hpp"
#include "massreach/vulkan.hpp"
#include "support.hpp"
#include "vk/vulkan_backend.hpp"

using namespace massreach;
using namespace massreach::test;
namespace fs = std::filesystem;

namespace {

// The built-in human standing at the origin, as the built-in targets place it.
const Actor kStanding{{0.0, kDefaultHumanPelvisHeight, 0.0}, {1.0, 0.0, 0.0, 0.0}};

ChainModel human_arm() {
  const Skeleton human = default_human();
  ChainModel chain = make_chain(human, "(built-in human)", "RightArm", "RightHand_end");
  apply_default_limits(chain, human);
  return chain;
}

glm::dvec3 standing_shoulder() {
  const ChainModel chain = human_arm();
  return glm::dvec3(chain_base(chain, kStanding) * glm::dvec4(chain.dofs[0].offset, 1.0));
}

// A job in memory, as prepare_job makes it from files, with the given demos and situations.
PreparedJob job_of(const DemoSet& demos, const std::vector<Situation>& situations,
                   const RetargetOptions& options) {
  PreparedJob job;
  job.spec.options = options;
  job.demos = demos;
  job.situations = situations;
  job.plan.retarget = make_retarget_plan(demos, situations, options);
  return job;
}

// Objects spread uniformly within `radius` of the standing human's right shoulder: many are too
// close for the arm to reach without folding against its limits, some lie behind it.
TargetSet hard_targets(int count, double radius, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const glm::dvec3 shoulder = standing_shoulder();
  TargetSet set;
  while (static_cast<int>(set.targets.size()) < count) {
    const glm::dvec3 offset(u(rng), u(rng), u(rng));
    if (glm::length(offset) > 1.0 || glm::length(offset) < 0.1) continue;
    Target target;
    target.object.position = shoulder + radius * offset;
    target.object.orientation = random_rotation(rng);
    target.actor = kStanding;
    set.targets.push_back(target);
  }
  return set;
}

// Writes the built-in demos and `targets` where the CLI reads them.
std::vector<std::string> job_files(const TempDir& dir, const TargetSet& targets) {
  const fs::path demos = write_text(dir / "demos.json", demos_json(default_demos()).dump());
  const fs::path file = write_text(dir / "targets.json", targets_json(targets).dump());
  return {"retarget", "--demos", demos.string(), "--targets", file.string()};
}

std::vector<std::string> concat(std::vector<std::string> a, const std::vector<std::string>& b) {
  a.insert(a.end(), b.begin(), b.end());
  return a;
}

nlohmann::json read_json(const fs::path& path) {
  return nlohmann::json::parse(read_text(path));
}

// Adds `delta` to element `index` of a float32 .npy file in place (one value altered).
void alter_float(const fs::path& npy, std::uint64_t index, float delta) {
  std::string bytes = read_text(npy);
  const std::size_t header =
      10 + (static_cast<unsigned char>(bytes[8]) |
            static_cast<std::size_t>(static_cast<unsigned char>(bytes[9])) << 8);
  float value = 0.0f;
  std::memcpy(&value, bytes.data() + header + index * 4, 4);
  value += delta;
  std::memcpy(bytes.data() + header + index * 4, &value, 4);
  write_text(npy, bytes);
}

}  // namespace

TEST_CASE("the independent reference agrees with the plan's frames on every kind of situation",
          "[cpu][verify]") {
  std::mt19937_64 rng(11);
  DemoSet demos;
  for (int d = 0; d < 3; ++d) {
    Demo demo;
    demo.name = "demo-" + std::to_string(d);
    demo.shoulder = random_point(rng, 1.0);
    demo.object = {random_point(rng, 1.0), random_rotation(rng)};
    for (int i = 0; i < 20; ++i) {
      demo.time.push_back(i / 120.0);
      demo.hand.push_back(random_point(rng, 1.0));
    }
    demos.demos.push_back(demo);
  }
  // Ordinary situations, and each degenerate one README names: anchor on the object, z along
  // up, and the object's +Y along z.
  std::vector<Situation> situations;
  for (int t = 0; t < 20; ++t) {
    situations.push_back({{random_point(rng, 1.0), random_rotation(rng)},
                          random_point(rng, 1.0),
                          random_point(rng, 1.0)});
  }
  const ObjectPose upright{{0.1, 1.0, 0.4}, {1.0, 0.0, 0.0, 0.0}};
  situations.push_back({upright, upright.position, upright.position});
  situations.push_back({upright, upright.position + glm::dvec3(0, 0.5, 0),
                        upright.position + glm::dvec3(0, -0.3, 0)});
  demos.demos[1].shoulder = demos.demos[1].object.position;
  demos.demos[1].hand[0] = demos.demos[1].object.position;

  for (const FrameKind frame : {FrameKind::ObjectShoulder, FrameKind::ObjectHand}) {
    for (const AxisMode axis : {AxisMode::Up, AxisMode::Object}) {
      for (const bool scale : {true, false}) {
        const PreparedJob job = job_of(demos, situations, {frame, axis, scale});
        const RetargetPlan& rp = job.plan.retarget;
        IkWorkspace ws;
        ClipReference independent, planned;
        double max_diff = 0.0;
        for (std::uint64_t c = 0; c < rp.clip_count(); ++c) {
          independent_reference_clip(job, c, ws, independent);
          reference_clip(job.plan, c, ws, planned);
          REQUIRE(independent.hand.size() == planned.hand.size());
          for (std::size_t f = 0; f < planned.hand.size(); ++f) {
            max_diff = std::max(max_diff, glm::length(independent.hand[f] - planned.hand[f]));
          }
        }
        INFO(to_string(frame) << ", axis " << to_string(axis) << (scale ? ", scaled" : ""));
        CHECK(max_diff < 1e-12);
      }
    }
  }
}

namespace {

// Runs `plan` on `backend` through run_job, checked against the independent reference of `job`.
VerifyReport checked_run(const PreparedJob& job, const JobPlan& plan, Backend& backend,
                         const fs::path& out) {
  ReferenceCheck check(job, kAllClips, VerifyRules{});
  RunOptions options;
  options.out_dir = out;
  options.verify = &check;
  run_job(plan, backend, options);
  return check.report();
}

// The fault: target 7's frame turned by 0.01 rad about its z axis, in the plan the backend runs
// only. A reference computed from that plan would agree with the backend exactly.
JobPlan with_wrong_frame(const JobPlan& plan) {
  JobPlan faulty = plan;
  Frame& frame = faulty.retarget.target_frames[7];
  frame.basis = glm::dmat3(glm::angleAxis(0.01, frame.basis[2])) * frame.basis;
  return faulty;
}

void check_fault_caught(const PreparedJob& job, Backend& backend) {
  const TempDir dir;
  const VerifyReport good = checked_run(job, job.plan, backend, dir / "good");
  CHECK(good.passed());
  CHECK(good.clips == job.plan.retarget.clip_count());
  CHECK(good.hand.max < 1e-6);

  const JobPlan faulty = with_wrong_frame(job.plan);
  const VerifyReport bad = checked_run(job, faulty, backend, dir / "bad");
  CHECK_FALSE(bad.passed());
  CHECK_FALSE(bad.hand_ok());
  CHECK(bad.hand.max > 1e-3);
  CHECK(faulty.retarget.target_of(bad.hand.worst.clip) == 7);

  // The plan-based reference shares the fault: it differs from the definitions just as much.
  IkWorkspace ws;
  ClipReference from_plan, from_definitions;
  reference_clip(faulty, bad.hand.worst.clip, ws, from_plan);
  independent_reference_clip(job, bad.hand.worst.clip, ws, from_definitions);
  const std::uint32_t f = bad.hand.worst.frame;
  CHECK(glm::length(from_plan.hand[f] - from_definitions.hand[f]) > 1e-3);
}

}  // namespace

TEST_CASE("a wrong frame in the plan the CPU backend runs is caught by the independent reference",
          "[cpu][verify]") {
  JobSpec spec;
  spec.ik = true;
  const auto backend = make_cpu_backend(2);
  check_fault_caught(prepare_job(spec), *backend);
}

TEST_CASE(
    "a wrong frame in the plan the Vulkan backend runs is caught by the independent "
    "reference",
    "[gpu][verify]") {
  const std::uint64_t validation_start = vulkan_validation_messages();
  JobSpec spec;
  spec.ik = true;
  VulkanBackend backend(VulkanOptions{});
  check_fault_caught(prepare_job(spec), backend);
  CHECK(vulkan_validation_messages() - validation_start == 0);
}

TEST_CASE("verify DIR and compare find one altered joint value and name it", "[cpu][verify]") {
  const TempDir dir;
  const fs::path a = dir / "a", b = dir / "b";
  const CliRun run = run_cli({"retarget", "--ik", "--backend", "cpu", "--bvh", "0", "--out",
                              a.string(), "--threads", "2"});
  INFO(run.output);
  REQUIRE(run.exit_code == 0);
  fs::copy(a, b, fs::copy_options::recursive);

  SECTION("unaltered: both exit 0 and the reports say so") {
    const CliRun verify =
        run_cli({"verify", a.string(), "--clips", "20", "--report", (dir / "v.json").string()});
    INFO(verify.output);
    CHECK(verify.exit_code == 0);
    CHECK(verify.output.find("verify:   ok") != std::string::npos);
    const nlohmann::json v = read_json(dir / "v.json");
    CHECK(v["format"] == "massreach.verify/1");
    CHECK(v["passed"] == true);
    CHECK(v["clips"] == 20);
    CHECK(v["checks"]["hand"]["passed"] == true);
    CHECK(v["checks"]["status"]["agreement"] == 1.0);

    const CliRun compare =
        run_cli({"compare", a.string(), b.string(), "--report", (dir / "c.json").string()});
    INFO(compare.output);
    CHECK(compare.exit_code == 0);
    const nlohmann::json c = read_json(dir / "c.json");
    CHECK(c["passed"] == true);
    CHECK(c["clips"] == 144);
    CHECK(c["checks"]["effector"]["max"] == 0.0);
  }

  SECTION("one value of joints.npy altered: found, named, exit 4") {
    // Clip 53 (demo 1, target 5), frame 40, DOF 3, on a frame the reference converged.
    const DemoSet demos = default_demos();
    const std::uint64_t targets = default_targets().targets.size();
    const std::uint64_t clip = 1 * targets + 5;
    const std::uint64_t point =
        demos.demos[0].hand.size() * targets + 5 * demos.demos[1].hand.size() + 40;
    const NpyArray status = read_npy(b / "ik_status.npy");
    REQUIRE(status.bytes()[point] == 0);
    const nlohmann::json job = read_json(b / "clips.json")["job"];
    const std::string dof = job["dofs"][3];
    alter_float(b / "joints.npy", point * job["dofs"].size() + 3, 0.05f);
    const std::string named = "clip " + std::to_string(clip) + ", frame 40, " + dof;

    const CliRun compare =
        run_cli({"compare", a.string(), b.string(), "--report", (dir / "c.json").string()});
    INFO(compare.output);
    CHECK(compare.exit_code == 4);
    CHECK(compare.output.find(named) != std::string::npos);
    CHECK(compare.output.find("verify:   FAILED") != std::string::npos);
    const nlohmann::json c = read_json(dir / "c.json");
    CHECK(c["passed"] == false);
    CHECK(c["checks"]["effector"]["passed"] == false);
    CHECK(c["checks"]["effector"]["worst"]["clip"] == clip);
    CHECK(c["checks"]["effector"]["worst"]["frame"] == 40);
    CHECK(c["checks"]["effector"]["worst"]["component"] == dof);
    CHECK(c["checks"]["hand"]["passed"] == true);

    const CliRun verify =
        run_cli({"verify", b.string(), "--clips", "144", "--report", (dir / "v.json").string()});
    INFO(verify.output);
    CHECK(verify.exit_code == 4);
    CHECK(verify.output.find(named) != std::string::npos);
    const nlohmann::json v = read_json(dir / "v.json");
    CHECK(v["passed"] == false);
    CHECK(v["checks"]["effector"]["worst"]["clip"] == clip);
    CHECK(v["checks"]["effector"]["worst"]["component"] == dof);
  }

  SECTION("results of different jobs are refused, naming the field") {
    const CliRun other = run_cli({"retarget", "--ik", "--backend", "cpu", "--bvh", "0",
                                  "--max-iterations", "8", "--out", b.string()});
    REQUIRE(other.exit_code == 0);
    const CliRun compare = run_cli({"compare", a.string(), b.string()});
    INFO(compare.output);
    CHECK(compare.exit_code == 2);
    CHECK(compare.output.find("job.ik_settings") != std::string::npos);
  }
}

TEST_CASE("compare takes the same job run from inputs elsewhere (another machine)",
          "[cpu][verify]") {
  const TempDir here, there;
  const TargetSet targets = hard_targets(4, 0.6, 5);
  const fs::path a = here / "a", b = there / "b";
  for (const auto& [dir, out] : {std::pair{&here, a}, std::pair{&there, b}}) {
    const CliRun run = run_cli(
        concat(job_files(*dir, targets), {"--ik", "--backend", "cpu", "--out", out.string()}));
    REQUIRE(run.exit_code == 0);
  }
  const CliRun compare = run_cli({"compare", a.string(), b.string()});
  INFO(compare.output);
  CHECK(compare.exit_code == 0);
  CHECK(compare.output.find("12 clips") != std::string::npos);
}

TEST_CASE("verify DIR refuses what is not a result, naming the file", "[cpu][verify]") {
  const TempDir dir;
  const CliRun run = run_cli({"verify", (dir / "nothing").string()});
  INFO(run.output);
  CHECK(run.exit_code == 2);
  CHECK(run.output.find("clips.json") != std::string::npos);
}

TEST_CASE("a target's shoulder or hand must be the actor's own, within 1 cm", "[cpu][verify]") {
  const ChainModel chain = human_arm();
  const glm::dvec3 shoulder = standing_shoulder();
  const glm::dvec3 hand =
      effector_position(chain, chain_base(chain, kStanding), rest_posture(chain));
  TargetSet targets;
  Target near;
  near.object.position = shoulder + glm::dvec3(0.0, -0.2, 0.4);
  near.actor = kStanding;
  near.shoulder = shoulder + glm::dvec3(0.005, 0.0, 0.0);
  near.hand = hand + glm::dvec3(0.0, 0.005, 0.0);
  targets.targets.push_back(near);
  const TempDir dir;
  const fs::path out = dir / "out";
  {
    const CliRun run = run_cli(
        concat(job_files(dir, targets), {"--ik", "--backend", "cpu", "--out", out.string()}));
    INFO(run.output);
    CHECK(run.exit_code == 0);
  }
  for (const char* field : {"shoulder", "hand"}) {
    TargetSet off = targets;
    Target wrong = near;
    if (std::string(field) == "shoulder") {
      wrong.shoulder = shoulder + glm::dvec3(0.0, 0.05, 0.0);
    } else {
      wrong.hand = hand + glm::dvec3(0.0, 0.0, -0.05);
    }
    off.targets.push_back(wrong);
    const fs::path refused = dir / (std::string("refused-") + field);
    const CliRun run = run_cli(
        concat(job_files(dir, off), {"--ik", "--backend", "cpu", "--out", refused.string()}));
    INFO(run.output);
    CHECK(run.exit_code == 2);
    CHECK(run.output.find(std::string("targets[1].") + field) != std::string::npos);
    CHECK(run.output.find("0.05") != std::string::npos);
    CHECK_FALSE(fs::exists(refused));
  }
}

TEST_CASE("README's example job is consistent and runs", "[cpu][verify]") {
  // The demos and targets blocks of README's "Using it", as a user would copy them.
  const std::string readme = read_text(fs::path(MASSREACH_SOURCE_DIR) / "README.md");
  const std::regex block("```json\\n([^`]*)```");
  std::vector<std::string> blocks;
  for (auto it = std::sregex_iterator(readme.begin(), readme.end(), block);
       it != std::sregex_iterator(); ++it) {
    blocks.push_back((*it)[1]);
  }
  REQUIRE(blocks.size() >= 2);
  REQUIRE(blocks[0].find("massreach.demos/1") != std::string::npos);
  REQUIRE(blocks[1].find("massreach.targets/1") != std::string::npos);
  const TempDir dir;
  const fs::path demos = write_text(dir / "demos.json", blocks[0]);
  const fs::path targets = write_text(dir / "targets.json", blocks[1]);
  const CliRun run =
      run_cli({"retarget", "--demos", demos.string(), "--targets", targets.string(), "--ik",
               "--backend", "cpu", "--verify", "--out", (dir / "out").string()});
  INFO(run.output);
  CHECK(run.exit_code == 0);
  CHECK(run.output.find("verify:   ok") != std::string::npos);
}

TEST_CASE("retarget --verify passes on hard jobs, objects within 0.6 m of the shoulder, on Vulkan",
          "[gpu][verify]") {
  const TempDir dir;
  const std::vector<std::string> files = job_files(dir, hard_targets(60, 0.6, 3));
  // Without repairs and with them (a repair's backward frames are verified from the next frame).
  for (const auto& [frame, repairs] : {std::pair{"object-shoulder", "0"},
                                       {"object-hand", "0"},
                                       {"object-shoulder", "8"},
                                       {"object-hand", "8"}}) {
    INFO(frame << ", repairs " << repairs);
    const std::string name = std::string(frame) + "-" + repairs;
    const fs::path gpu = dir / ("gpu-" + name);
    const fs::path cpu = dir / ("cpu-" + name);
    const CliRun run = run_cli(
        concat(files, {"--frame", frame, "--ik", "--ik-repairs", repairs, "--backend", "vulkan",
                       "--verify", "--verify-clips", "60", "--bvh", "0", "--out", gpu.string()}));
    INFO(run.output);
    CHECK(run.exit_code == 0);
    CHECK(run.output.find("verify:   ok") != std::string::npos);
    // Without repairs, the summary counts the frames missed and suggests them (README).
    CHECK((run.output.find("may converge") != std::string::npos) == (std::string(repairs) == "0"));
    const CliRun reference =
        run_cli(concat(files, {"--frame", frame, "--ik", "--ik-repairs", repairs, "--backend",
                               "cpu", "--bvh", "0", "--out", cpu.string()}));
    REQUIRE(reference.exit_code == 0);

    // A hard job: a good share of its frames do not converge.
    const NpyArray status = read_npy(cpu / "ik_status.npy");
    std::size_t unconverged = 0;
    for (const std::uint8_t s : status.bytes()) unconverged += s != 0;
    INFO(unconverged << " of " << status.bytes().size() << " frames not converged");
    CHECK(unconverged * 20 > status.bytes().size());

    const CliRun compare = run_cli({"compare", cpu.string(), gpu.string()});
    INFO(compare.output);
    CHECK(compare.exit_code == 0);
  }
}

TEST_CASE("the box rule finds checked joints outside the limits or faster than the bound",
          "[cpu][verify]") {
  JobSpec spec;
  spec.ik = true;
  const PreparedJob job = prepare_job(spec);
  const ChainModel& chain = job.plan.ik->chain;
  const std::size_t dofs = chain.dofs.size();
  IkWorkspace ws;
  ClipReference reference;
  independent_reference_clip(job, 0, ws, reference);
  REQUIRE(reference.hand.size() > 20);

  VerifyReport unaltered;
  compare_clip(job, 0, reference, reference, unaltered);
  CHECK(unaltered.box_ok());
  CHECK(unaltered.box.frames == reference.hand.size());

  // One DOF of frame 12 held 0.01 rad past its upper limit.
  ClipReference outside = reference;
  outside.joints[12 * dofs + 1] = chain.dofs[1].upper + 0.01;
  VerifyReport past_limit;
  compare_clip(job, 0, reference, outside, past_limit);
  CHECK_FALSE(past_limit.box_ok());
  CHECK_FALSE(past_limit.passed());
  CHECK(past_limit.box.max >= 0.01 - 1e-12);
  CHECK(past_limit.box.worst.component == chain.dofs[1].name);

  // Frames 12 onward shifted by twice a DOF's bound per frame: inside the limits, but frame 12
  // moves too fast from frame 11.
  ClipReference too_fast = reference;
  const std::vector<double>& time = job.demos.demos[0].time;
  const double bound = chain.dofs[3].max_velocity * (time[1] - time[0]);
  for (std::size_t f = 12; f < too_fast.hand.size(); ++f) {
    double& q = too_fast.joints[f * dofs + 3];
    q = std::clamp(q + 2.0 * bound, chain.dofs[3].lower, chain.dofs[3].upper);
  }
  VerifyReport fast;
  compare_clip(job, 0, reference, too_fast, fast);
  CHECK_FALSE(fast.box_ok());
  CHECK(fast.box.worst.frame >= 12);
  CHECK(fast.box.worst.component == chain.dofs[3].name);
}
