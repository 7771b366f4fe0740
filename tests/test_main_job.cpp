// The README's main job as scripts/main-job.sh runs it (scripts/crowd-bank.sh: the same commands
// and options), with fewer targets per actor: a solver or default change that breaks the README's
// main command, its --verify included, fails here.
#include <filesystem>
#include <string>

#include <catch2/catch.hpp>

#include "support.hpp"

using namespace massreach::test;
using Catch::Matchers::Contains;
namespace fs = std::filesystem;

TEST_CASE("the main job (scripts/crowd-bank.sh, 2 targets per actor) passes its --verify",
          "[gpu][cli][main-job]") {
  const TempDir dir;
  const fs::path out = dir / "bank";
  const ShellResult run = run_shell(
      "bash " + shell_quote(std::string(MASSREACH_SOURCE_DIR) + "/scripts/crowd-bank.sh") + " " +
      shell_quote(MASSREACH_CLI) + " " + shell_quote(out.string()) + " 2");
  INFO(run.output);
  REQUIRE(run.status == 0);
  throw_on_validation_messages(run.output);
  // The take's 10 reaches against 2 targets for each of the crowd's 16 actors, on the GPU.
  CHECK_THAT(run.output, Contains("10 demos x 32 targets -> 320 clips"));
  CHECK_THAT(run.output, Contains("backend:  vulkan"));
  // --verify checked every clip (fewer than its 1000) and every check passed.
  CHECK_THAT(run.output, Contains("(baseline): 320 clips"));
  CHECK_THAT(run.output, !Contains("FAILED"));
  CHECK_THAT(run.output, Contains("verify:   ok"));
  CHECK(read_result_clips(out).size() == 320);
  CHECK(fs::exists(out / "bvh" / "clip_7.bvh"));
  CHECK_FALSE(fs::exists(out / "bvh" / "clip_8.bvh"));
}
