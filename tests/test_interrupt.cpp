// Interrupted jobs, as a user interrupts them: SIGINT and SIGTERM stop the massreach binary
// between chunks, it says so, removes what it wrote and exits 130 / 143; SIGKILL leaves only a
// DIR.partial that the next run removes. Any earlier result stays whole throughout.
#include <signal.h>

#include <chrono>
#include <functional>
#include <map>
#include <random>
#include <thread>
#include <tuple>

#include <catch2/catch.hpp>

#include "io/result_dir.hpp"
#include "massreach/defaults.hpp"
#include "support.hpp"

using namespace massreach;
using massreach::test::CliProcess;
using massreach::test::directory_files;
using massreach::test::read_text;
using massreach::test::run_cli;
using massreach::test::TempDir;
using massreach::test::write_text;
using nlohmann::json;
namespace fs = std::filesystem;

namespace {

// The built-in demos against 3000 targets, IK on one CPU thread in small chunks: far longer than
// a test waits, so every signal lands mid-run.
std::vector<std::string> long_job(const TempDir& dir, const fs::path& out) {
  std::mt19937_64 rng(3);
  TargetSet targets;
  for (int t = 0; t < 3000; ++t) {
    Target target;
    target.object.position = glm::dvec3(-0.3, 1.1, 0.4) + test::random_point(rng, 0.15);
    target.actor = Actor{glm::dvec3(0, 0.98, 0), glm::dquat(1, 0, 0, 0)};
    targets.targets.push_back(target);
  }
  write_text(dir / "demos.json", test::demos_json(default_demos()).dump());
  write_text(dir / "targets.json", test::targets_json(targets).dump());
  return {"retarget",
          "--demos",
          (dir / "demos.json").string(),
          "--targets",
          (dir / "targets.json").string(),
          "--ik",
          "--backend",
          "cpu",
          "--threads",
          "1",
          "--bvh",
          "0",
          "--chunk-points",
          "256",
          "--out",
          out.string()};
}

// Waits until the run has started writing (its DIR.partial holds clips.json).
bool wait_for_partial(const fs::path& out) {
  fs::path partial = out;
  partial += ".partial";
  for (int i = 0; i < 600; ++i) {
    if (fs::exists(partial / "hand.npy")) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return false;
}

// A massreach.sequence/1 file of `reaches` objects around the built-in actor's reach.
fs::path sequence_file(const TempDir& dir, const std::string& name, int reaches) {
  std::mt19937_64 rng(5);
  json objects = json::array();
  for (int r = 0; r < reaches; ++r) {
    const glm::dvec3 p = glm::dvec3(0.2, 1.1, 0.4) + test::random_point(rng, 0.15);
    objects.push_back({{"position", {p.x, p.y, p.z}}});
  }
  const json doc = {{"format", "massreach.sequence/1"},
                    {"actor", {{"position", {0.5, 0.98, 0.0}}}},
                    {"objects", objects}};
  return write_text(dir / name, doc.dump());
}

// Whether the process has installed its own handler for `sig` (its SigCgt mask in /proc): until
// then a signal would end it by the default action, not test the clean stop.
bool catches(const CliProcess& process, int sig) {
  const std::string status =
      read_text(fs::path("/proc") / std::to_string(process.pid()) / "status");
  const std::size_t at = status.find("SigCgt:");
  if (at == std::string::npos) return false;
  const unsigned long long mask = std::stoull(status.substr(at + 7), nullptr, 16);
  return (mask >> (sig - 1)) & 1u;
}

bool wait_until_catches(const CliProcess& process, int sig) {
  for (int i = 0; i < 600; ++i) {
    if (catches(process, sig)) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return false;
}

// Runs the job `args` once per signal (SIGINT, then SIGTERM), signals it once `running` says the
// signal will land mid-run, and checks that it stopped cleanly: said so, exit 130 / 143, its
// DIR.partial removed and the earlier result at `out` unchanged.
void check_signals_stop_cleanly(const std::vector<std::string>& args, const fs::path& out,
                                const std::function<bool(const CliProcess&, int)>& running) {
  const auto earlier_files = directory_files(out);
  fs::path partial = out;
  partial += ".partial";
  for (const auto& [sig, name, code] :
       {std::tuple{SIGINT, "SIGINT", 130}, std::tuple{SIGTERM, "SIGTERM", 143}}) {
    CliProcess job(args);
    REQUIRE(running(job, sig));
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    job.signal(sig);
    const auto run = job.wait();
    INFO(run.output);
    CHECK(run.exit_code == code);
    CHECK_THAT(run.output, Catch::Contains(std::string("interrupted by ") + name) &&
                               Catch::Contains("removed"));
    CHECK_FALSE(fs::exists(partial));
    CHECK(directory_files(out) == earlier_files);
  }
}

}  // namespace

TEST_CASE("SIGINT and SIGTERM stop a sequence cleanly: said, removed, exit 130 / 143",
          "[cpu][cli][sequence]") {
  const TempDir dir;
  const fs::path out = dir / "out";
  const auto earlier =
      run_cli({"sequence", "--objects", sequence_file(dir, "short.json", 2).string(), "--backend",
               "cpu", "--out", out.string()});
  INFO(earlier.output);
  REQUIRE(earlier.exit_code == 0);
  // Far more reaches than a test waits for (minutes of IK), so the signal lands mid-run.
  const fs::path long_sequence = sequence_file(dir, "long.json", 20000);

  check_signals_stop_cleanly(
      {"sequence", "--objects", long_sequence.string(), "--backend", "cpu", "--out", out.string()},
      out, wait_until_catches);
}

TEST_CASE("SIGINT and SIGTERM stop a job cleanly: said, removed, exit 130 / 143", "[cpu][cli]") {
  const TempDir dir;
  const fs::path out = dir / "out";
  const auto earlier = run_cli({"retarget", "--backend", "cpu", "--out", out.string()});
  REQUIRE(earlier.exit_code == 0);
  const auto earlier_files = directory_files(out);

  check_signals_stop_cleanly(long_job(dir, out), out,
                             [&](const CliProcess&, int) { return wait_for_partial(out); });
  // A later run into the same --out works.
  const auto later = run_cli(
      {"retarget", "--backend", "cpu", "--frame", "object-shoulder", "--out", out.string()});
  INFO(later.output);
  CHECK(later.exit_code == 0);
  CHECK(directory_files(out) != earlier_files);
}

TEST_CASE("SIGKILL mid-run leaves the earlier result whole and the next run recovers",
          "[cpu][cli]") {
  const TempDir dir;
  const fs::path out = dir / "out";
  REQUIRE(run_cli({"retarget", "--backend", "cpu", "--out", out.string()}).exit_code == 0);
  const auto earlier_files = directory_files(out);
  {
    CliProcess job(long_job(dir, out));
    REQUIRE(wait_for_partial(out));
    job.signal(SIGKILL);
    CHECK(job.wait().exit_code == 128 + SIGKILL);
  }
  // Nothing that looks complete: the unfinished result is only under its .partial name.
  CHECK(directory_files(out) == earlier_files);
  CHECK(read_text(dir / "out.partial" / kResultMarker).find("writing") != std::string::npos);
  const auto next = run_cli({"retarget", "--backend", "cpu", "--out", out.string()});
  INFO(next.output);
  CHECK(next.exit_code == 0);
  CHECK_FALSE(fs::exists(dir / "out.partial"));
  CHECK(directory_files(out) == earlier_files);
}
