// Determinism as a tested property: the same input, device and options give byte-identical
// result files, whatever the chunk size and, on the CPU reference, the thread count (clips.json
// records neither).
#include <map>
#include <string>

#include <catch2/catch.hpp>

#include "support.hpp"

using massreach::test::directory_files;
using massreach::test::read_text;
using massreach::test::run_cli;
using massreach::test::TempDir;
namespace fs = std::filesystem;

namespace {

// The built-in job with IK and a few BVH clips, into `out` with `extra` options.
std::map<std::string, std::string> run_job(const fs::path& out,
                                           const std::vector<std::string>& extra) {
  std::vector<std::string> args{"retarget", "--ik", "--bvh", "3", "--out", out.string()};
  args.insert(args.end(), extra.begin(), extra.end());
  const auto run = run_cli(args);
  INFO(run.output);
  REQUIRE(run.exit_code == 0);
  return directory_files(out);
}

}  // namespace

TEST_CASE("CPU reference: byte-identical across runs, thread counts and chunk sizes",
          "[cpu][cli][determinism]") {
  const TempDir dir;
  const auto first = run_job(dir / "a", {"--backend", "cpu", "--threads", "1"});
  REQUIRE(first.count("joints.npy") == 1);
  REQUIRE(first.count("bvh/clip_2.bvh") == 1);
  CHECK(run_job(dir / "b", {"--backend", "cpu", "--threads", "1"}) == first);
  CHECK(run_job(dir / "c", {"--backend", "cpu", "--threads", "2"}) == first);
  CHECK(run_job(dir / "d", {"--backend", "cpu", "--threads", "2", "--chunk-points", "333"}) ==
        first);
}

TEST_CASE("Vulkan: byte-identical across runs and chunk sizes on one device",
          "[gpu][cli][determinism]") {
  const TempDir dir;
  const auto first = run_job(dir / "a", {"--backend", "vulkan"});
  REQUIRE(first.count("joints.npy") == 1);
  CHECK(run_job(dir / "b", {"--backend", "vulkan"}) == first);
  CHECK(run_job(dir / "c", {"--backend", "vulkan", "--chunk-points", "333"}) == first);
}
