// Result directories replaced atomically: the recovery of every intermediate state, and kill
// tests that SIGKILL a forked run_job after each step of the commit, then check that the old or
// the new result is whole and that the next run recovers.
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <map>
#include <string>

#include <catch2/catch.hpp>

#include "io/result_dir.hpp"
#include "massreach/backend.hpp"
#include "massreach/defaults.hpp"
#include "massreach/engine.hpp"
#include "massreach/error.hpp"
#include "support.hpp"

using namespace massreach;
using massreach::test::directory_files;
using massreach::test::read_text;
using massreach::test::TempDir;
using massreach::test::write_text;
namespace fs = std::filesystem;

namespace {

// A small IK job: seeds 1 and 2 give different results to tell the old from the new.
void write_result(const fs::path& out, std::uint64_t seed) {
  const JobPlan plan = random_reach_plan(3, 12, seed);
  const auto backend = make_cpu_backend(1);
  RunOptions options;
  options.out_dir = out;
  options.max_chunk_points = 20;
  run_job(plan, *backend, options);
}

CommitStep g_kill_step = CommitStep::MarkedComplete;

void kill_at_step(CommitStep step) {
  if (step == g_kill_step) ::kill(::getpid(), SIGKILL);
}

fs::path with_suffix(const fs::path& p, const char* suffix) {
  fs::path s = p;
  s += suffix;
  return s;
}

}  // namespace

TEST_CASE("a result is replaced whole: SIGKILL after each commit step, then the next run",
          "[cpu][result]") {
  const TempDir dir;
  write_result(dir / "old", 1);
  write_result(dir / "new", 2);
  const auto old_files = directory_files(dir / "old");
  const auto new_files = directory_files(dir / "new");
  REQUIRE(old_files != new_files);
  REQUIRE(old_files.count(kResultMarker) == 1);

  const struct {
    CommitStep step;
    const char* name;
  } steps[] = {{CommitStep::MarkedComplete, "marked complete"},
               {CommitStep::OldMovedAside, "old moved aside"},
               {CommitStep::NewMovedIn, "new moved in"},
               {CommitStep::OldRemoved, "old removed"}};
  for (const auto& [step, name] : steps) {
    SECTION(std::string("killed after: ") + name) {
      const fs::path out = dir / "out";
      fs::copy(dir / "old", out, fs::copy_options::recursive);
      const pid_t child = ::fork();
      REQUIRE(child >= 0);
      if (child == 0) {
        g_kill_step = step;
        set_commit_hook_for_testing(&kill_at_step);
        try {
          write_result(out, 2);
        } catch (...) {
        }
        ::_exit(0);  // not reached when the hook kills
      }
      int status = 0;
      REQUIRE(::waitpid(child, &status, 0) == child);
      REQUIRE(WIFSIGNALED(status));
      REQUIRE(WTERMSIG(status) == SIGKILL);

      // Whole at once: the old result before the new one is in, the new one after; the only gap
      // (after the old moved aside) is a complete new result beside the old one, which the next
      // run's recovery moves in.
      const bool new_in = step == CommitStep::NewMovedIn || step == CommitStep::OldRemoved;
      if (step == CommitStep::OldMovedAside) {
        CHECK_FALSE(fs::exists(out));
        CHECK(directory_files(with_suffix(out, ".replaced")) == old_files);
        CHECK(directory_files(with_suffix(out, ".partial")) ==
              new_files);  // marker says complete, contents equal
        recover_result_directory(out);
        CHECK(directory_files(out) == new_files);
      } else {
        CHECK(directory_files(out) == (new_in ? new_files : old_files));
      }

      // The next run recovers and replaces it; nothing is left beside it.
      write_result(out, 1);
      CHECK(directory_files(out) == old_files);
      CHECK_FALSE(fs::exists(with_suffix(out, ".partial")));
      CHECK_FALSE(fs::exists(with_suffix(out, ".replaced")));
    }
  }
}

TEST_CASE("recovery from half-removed leftovers, and refusal of what massreach did not make",
          "[cpu][result]") {
  const TempDir dir;
  const fs::path out = dir / "res";
  write_result(out, 1);
  const auto files = directory_files(out);

  SECTION("an aside directory cut short while being removed: marker only, or empty") {
    fs::create_directory(with_suffix(out, ".replaced"));
    write_text(with_suffix(out, ".replaced") / kResultMarker,
               "massreach result\nstate: complete\n");
    recover_result_directory(out);
    CHECK_FALSE(fs::exists(with_suffix(out, ".replaced")));
    fs::create_directory(with_suffix(out, ".replaced"));
    recover_result_directory(out);
    CHECK_FALSE(fs::exists(with_suffix(out, ".replaced")));
    CHECK(directory_files(out) == files);
  }
  SECTION("a partial result killed while being written is removed") {
    fs::create_directory(with_suffix(out, ".partial"));
    write_text(with_suffix(out, ".partial") / kResultMarker, "massreach result\nstate: writing\n");
    write_text(with_suffix(out, ".partial") / "hand.npy", "truncated");
    recover_result_directory(out);
    CHECK_FALSE(fs::exists(with_suffix(out, ".partial")));
    CHECK(directory_files(out) == files);
  }
  SECTION("an unfinished new result never replaces a moved-aside old one") {
    fs::rename(out, with_suffix(out, ".replaced"));
    fs::create_directory(with_suffix(out, ".partial"));
    write_text(with_suffix(out, ".partial") / kResultMarker, "massreach result\nstate: writing\n");
    recover_result_directory(out);
    CHECK(directory_files(out) == files);
    CHECK_FALSE(fs::exists(with_suffix(out, ".partial")));
    CHECK_FALSE(fs::exists(with_suffix(out, ".replaced")));
  }
  SECTION("a DIR.partial without the marker is refused, not deleted") {
    fs::create_directory(with_suffix(out, ".partial"));
    const fs::path important = with_suffix(out, ".partial") / "important.txt";
    write_text(important, "keep me");
    CHECK_THROWS_WITH(write_result(out, 2),
                      Catch::Contains("res.partial") && Catch::Contains("not made by massreach"));
    CHECK(read_text(important) == "keep me");
    CHECK(directory_files(out) == files);
  }
  SECTION("a directory that is not a result is refused") {
    const fs::path other = dir / "other";
    fs::create_directory(other);
    write_text(other / "notes.txt", "mine");
    CHECK_THROWS_WITH(write_result(other, 2), Catch::Contains("not an earlier massreach result"));
    CHECK(read_text(other / "notes.txt") == "mine");
    CHECK_FALSE(fs::exists(with_suffix(other, ".partial")));
  }
  SECTION("an earlier result without the marker (clips.json only) is replaced") {
    fs::remove(out / kResultMarker);
    write_result(out, 2);
    CHECK(directory_files(out) != files);
    CHECK(fs::exists(out / kResultMarker));
  }
}
