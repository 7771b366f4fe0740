#pragma once
// A result directory that is replaced atomically enough that a kill at any instant leaves either
// the old or the new result whole, and the next run puts things right.
//
// Steps (rename aside, not a symlink swap: the result stays a plain directory that every tool
// opens, and one rename is atomic on every POSIX file system):
//   1. DIR.partial is created with massreach's marker file (state "writing") and filled;
//   2. the marker is rewritten to "complete";
//   3. an existing DIR is renamed to DIR.replaced (the old result, still whole);
//   4. DIR.partial is renamed to DIR (the new result, whole);
//   5. DIR.replaced is removed, its marker last.
// Between 3 and 4 DIR is absent for the time of one rename; a run started afterwards finds
// DIR.replaced and a complete DIR.partial and moves the new result in (recover_result_directory).
// Nothing is removed unless it carries the marker (or is empty): a DIR.partial that massreach did
// not make is refused with an error, never deleted.
#include <filesystem>
#include <string>

namespace massreach {

// The marker file in every directory massreach writes as a result.
inline constexpr const char* kResultMarker = ".massreach-result";

// The steps of ResultDirectory::commit(), in order; the test hook is called after each.
enum class CommitStep { MarkedComplete, OldMovedAside, NewMovedIn, OldRemoved };

// Test-only: called after each commit step (kill tests stop the process there). Not an option:
// nothing but the tests sets it.
using CommitHook = void (*)(CommitStep step);
void set_commit_hook_for_testing(CommitHook hook);

// Brings `target` and its DIR.partial / DIR.replaced siblings back to a state with no leftovers
// from an interrupted run: a complete new result left beside a moved-aside old one is moved in;
// leftovers carrying the marker (or empty) are removed. Throws Error naming a leftover that
// massreach did not make.
void recover_result_directory(const std::filesystem::path& target);

class ResultDirectory {
 public:
  // Recovers, checks that `target` is absent, empty or an earlier result (the marker, or from
  // before it existed clips.json of a job or metrics.json of an experiment),
  // and creates DIR.partial with its marker.
  explicit ResultDirectory(std::filesystem::path target);
  // Removes DIR.partial unless committed.
  ~ResultDirectory();
  ResultDirectory(const ResultDirectory&) = delete;
  ResultDirectory& operator=(const ResultDirectory&) = delete;

  const std::filesystem::path& staging() const { return staging_; }
  std::filesystem::path path(const std::string& name) const { return staging_ / name; }
  // Steps 2 to 5 above.
  void commit();

 private:
  std::filesystem::path target_;
  std::filesystem::path staging_;
  bool committed_ = false;
};

}  // namespace massreach
