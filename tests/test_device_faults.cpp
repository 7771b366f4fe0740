// Device memory limits: allocations that do not fit shrink the chunk and retry (tested by capping
// the memory the engine may use), and a job larger than the memory runs in chunks. The lost
// device is in test_vulkan_internals.cpp (it needs the submission's fault hook).
#include <catch2/catch.hpp>

#include "massreach/io.hpp"
#include "support.hpp"

using namespace massreach;
using massreach::test::directory_files;
using massreach::test::run_cli;
using massreach::test::TempDir;
namespace fs = std::filesystem;

TEST_CASE("a memory limit below the job's needs: chunks shrink, the result is the same",
          "[gpu][cli][memory]") {
  const TempDir dir;
  const std::vector<std::string> job{"retarget", "--ik", "--bvh", "0", "--backend", "vulkan"};
  auto args = job;
  args.insert(args.end(), {"--out", (dir / "free").string()});
  const auto free_run = run_cli(args);
  INFO(free_run.output);
  REQUIRE(free_run.exit_code == 0);
  CHECK_THAT(free_run.output, Catch::Contains(" 1 chunk(s)"));
  // The built-in job's outputs take 48 bytes a point (hand, 7 joints, error, status) in each of
  // two slots; 200 kB holds the inputs and a small fraction of that.
  const std::uint64_t points = read_npy(dir / "free" / "ik_error.npy").shape[0];
  REQUIRE(points * 48 * 2 > 8 * 200000);
  args = job;
  args.insert(args.end(), {"--memory-limit", "200000", "--out", (dir / "capped").string()});
  const auto capped = run_cli(args);
  INFO(capped.output);
  REQUIRE(capped.exit_code == 0);
  CHECK_THAT(capped.output, Catch::Contains("does not fit in memory") &&
                                Catch::Contains("memory limit of 200000 bytes") &&
                                Catch::Contains("retrying with"));
  CHECK_THAT(capped.output, !Catch::Contains(" 1 chunk(s)"));
  CHECK(directory_files(dir / "capped") == directory_files(dir / "free"));

  // Too little even for the inputs: a clear error, nothing written.
  args = job;
  args.insert(args.end(), {"--memory-limit", "1000", "--out", (dir / "none").string()});
  const auto starved = run_cli(args);
  INFO(starved.output);
  CHECK(starved.exit_code == 1);
  CHECK_THAT(starved.output, Catch::Contains("memory limit of 1000 bytes"));
  CHECK_FALSE(fs::exists(dir / "none"));
  CHECK_FALSE(fs::exists(dir / "none.partial"));

  // Inputs that fit the limit but not the half that repairs leave the job: the error says so
  // and how to give the job all of it; without repairs that hint is not given.
  for (const std::string repairs : {"8", "0"}) {
    args = job;
    args.insert(args.end(), {"--memory-limit", "20000", "--ik-repairs", repairs, "--out",
                             (dir / ("half-" + repairs)).string()});
    const auto halved = run_cli(args);
    INFO(halved.output);
    CHECK(halved.exit_code == 1);
    CHECK_THAT(halved.output, Catch::Contains("memory limit of 20000 bytes"));
    CHECK((halved.output.find("that repairs hold for their own buffers") != std::string::npos) ==
          (repairs == "8"));
    CHECK_FALSE(fs::exists(dir / ("half-" + repairs)));
    CHECK_FALSE(fs::exists(dir / ("half-" + repairs + ".partial")));
  }
}
