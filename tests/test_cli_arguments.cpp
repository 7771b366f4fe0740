// Command lines massreach refuses: options that mean nothing without another, or that contradict
// one, are bad input (exit 2, a message naming them, nothing written), never silently ignored.
#include <filesystem>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include "massreach/defaults.hpp"
#include "support.hpp"

using namespace massreach;
using namespace massreach::test;
using Catch::Matchers::Contains;
namespace fs = std::filesystem;

TEST_CASE("retarget refuses option combinations that mean nothing, with exit 2", "[cpu][cli]") {
  TempDir dir;
  const fs::path out = dir / "out";
  const std::string demos =
      write_text(dir / "demos.json", demos_json(default_demos()).dump()).string();
  const std::string cmu = (kBvhDir / "01_01.bvh").string();
  struct Refused {
    std::vector<std::string> args;
    std::vector<std::string> message;
  };
  const std::vector<Refused> cases{
      {{"--demos", demos}, {"--demos requires --targets"}},
      {{"--skeleton-units", "0.01"}, {"--skeleton-units requires --skeleton"}},
      {{"--ik", "--body-frame", "3"}, {"--body-frame requires --skeleton"}},
      {{"--ik", "--skeleton", cmu, "--body-frame", "3", "--body-pose", "zero"},
       {"--body-pose excludes --body-frame"}},
      {{"--body-pose", "sitting"}, {"--body-pose", "sitting"}},
      {{"--bvh", "all"}, {"--bvh requires --ik"}},
      {{"--tolerance", "1e-4"}, {"--tolerance requires --ik"}},
      {{"--verify-clips", "3"}, {"--verify-clips requires --verify"}},
      {{"--verify", "--verify-ik-tolerance", "1e-3"}, {"--effector-tolerance requires --ik"}},
      {{"--ik", "--skeleton", cmu, "--skeleton-units", "0.056444", "--body-frame", "5000"},
       {cmu, "no frame 5000", "the file holds 2752 frames"}},
  };
  for (const Refused& refused : cases) {
    std::vector<std::string> args{"retarget", "--backend", "cpu", "--out", out.string()};
    args.insert(args.end(), refused.args.begin(), refused.args.end());
    const CliRun run = run_cli(args);
    INFO(run.output);
    CHECK(run.exit_code == 2);
    for (const std::string& part : refused.message) CHECK_THAT(run.output, Contains(part));
    CHECK_FALSE(fs::exists(out));
    CHECK_FALSE(fs::exists(fs::path(out.string() + ".partial")));
  }
}
