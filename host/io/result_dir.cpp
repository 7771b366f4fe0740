#include "io/result_dir.hpp"

#include <fstream>
#include <string>
#include <system_error>

#include "massreach/error.hpp"

namespace massreach {

namespace fs = std::filesystem;

namespace {

CommitHook g_commit_hook = nullptr;

enum class MarkerState { None, Writing, Complete };

constexpr const char* kWriting = "massreach result\nstate: writing\n";
constexpr const char* kComplete = "massreach result\nstate: complete\n";

fs::path sibling(const fs::path& target, const char* suffix) {
  fs::path p = target;
  p += suffix;
  return p;
}

void write_marker(const fs::path& dir, const char* text) {
  const fs::path marker = dir / kResultMarker;
  std::ofstream out(marker, std::ios::binary | std::ios::trunc);
  out << text;
  out.close();
  if (!out) throw Error(marker.string() + ": cannot write the result marker");
}

MarkerState marker_state(const fs::path& dir) {
  std::ifstream in(dir / kResultMarker, std::ios::binary);
  if (!in) return MarkerState::None;
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  return text == kComplete ? MarkerState::Complete : MarkerState::Writing;
}

void rename_or_throw(const fs::path& from, const fs::path& to, const char* what) {
  std::error_code ec;
  fs::rename(from, to, ec);
  if (ec) {
    throw Error(from.string() + ": cannot rename to " + to.string() + " (" + what +
                "): " + ec.message());
  }
}

// Removes a directory massreach made: everything but the marker first, the marker last, so a
// removal cut short leaves either the marker (removed next time) or an empty directory.
void remove_marked(const fs::path& dir) {
  std::error_code ec;
  if (!fs::exists(dir, ec)) return;
  if (!fs::is_directory(dir) || (!fs::is_empty(dir) && marker_state(dir) == MarkerState::None)) {
    throw Error(dir.string() + ": exists and was not made by massreach (no " + kResultMarker +
                " marker); refusing to remove it: move it away");
  }
  for (const fs::directory_entry& entry : fs::directory_iterator(dir)) {
    if (entry.path().filename() == kResultMarker) continue;
    fs::remove_all(entry.path(), ec);
    if (ec) throw Error(entry.path().string() + ": cannot remove: " + ec.message());
  }
  fs::remove(dir / kResultMarker, ec);
  fs::remove(dir, ec);
  if (ec) throw Error(dir.string() + ": cannot remove: " + ec.message());
}

void step_done(CommitStep step) {
  if (g_commit_hook != nullptr) g_commit_hook(step);
}

fs::path without_trailing_slash(fs::path target) {
  if (target.filename().empty()) target = target.parent_path();
  return target;
}

}  // namespace

void set_commit_hook_for_testing(CommitHook hook) {
  g_commit_hook = hook;
}

void recover_result_directory(const fs::path& target_path) {
  const fs::path target = without_trailing_slash(target_path);
  const fs::path staging = sibling(target, ".partial");
  const fs::path aside = sibling(target, ".replaced");
  std::error_code ec;
  if (fs::exists(aside, ec) && !fs::exists(target, ec)) {
    // Cut off between steps 3 and 4: the new result is complete, the old one moved aside.
    if (marker_state(staging) == MarkerState::Complete) {
      rename_or_throw(staging, target, "recovering the new result of an interrupted run");
    } else if (marker_state(aside) != MarkerState::None) {
      rename_or_throw(aside, target, "restoring the earlier result of an interrupted run");
    }
  }
  remove_marked(aside);
  remove_marked(staging);
}

ResultDirectory::ResultDirectory(fs::path target) : target_(without_trailing_slash(target)) {
  recover_result_directory(target_);
  std::error_code ec;
  if (fs::exists(target_) &&
      !(fs::is_directory(target_) &&
        (fs::is_empty(target_) || marker_state(target_) != MarkerState::None ||
         fs::exists(target_ / "clips.json") || fs::exists(target_ / "metrics.json")))) {
    throw Error(target_.string() +
                ": exists and is not an earlier massreach result; refusing to replace it");
  }
  staging_ = sibling(target_, ".partial");
  fs::create_directories(staging_, ec);
  if (ec) throw Error(staging_.string() + ": cannot create directory: " + ec.message());
  write_marker(staging_, kWriting);
}

ResultDirectory::~ResultDirectory() {
  if (committed_) return;
  try {
    remove_marked(staging_);
  } catch (const Error&) {
    // Left for the next run's recovery; the destructor must not throw.
  }
}

void ResultDirectory::commit() {
  write_marker(staging_, kComplete);
  step_done(CommitStep::MarkedComplete);
  const fs::path aside = sibling(target_, ".replaced");
  const bool replacing = fs::exists(target_);
  if (replacing) {
    // An earlier result from before the marker existed gets one, so the aside copy is removable.
    if (marker_state(target_) == MarkerState::None) write_marker(target_, kComplete);
    rename_or_throw(target_, aside, "moving the earlier result aside");
  }
  step_done(CommitStep::OldMovedAside);
  std::error_code ec;
  fs::rename(staging_, target_, ec);
  if (ec) {
    if (replacing) fs::rename(aside, target_, ec);  // put the earlier result back
    throw Error(staging_.string() + ": cannot rename to " + target_.string() +
                " (moving the result into place): " + ec.message());
  }
  committed_ = true;
  step_done(CommitStep::NewMovedIn);
  if (replacing) remove_marked(aside);
  step_done(CommitStep::OldRemoved);
}

}  // namespace massreach
