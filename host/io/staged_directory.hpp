#pragma once
// A result directory that appears whole or not at all: built under NAME.partial and renamed into
// place only when complete, so a failed run leaves nothing half-written behind.
#include <filesystem>
#include <string>

namespace massreach {

class StagedDirectory {
 public:
  // An existing `target` is replaced only if it is empty or holds an earlier result (clips.json or
  // metrics.json); anything else throws Error before anything is written.
  explicit StagedDirectory(std::filesystem::path target);
  ~StagedDirectory();
  StagedDirectory(const StagedDirectory&) = delete;
  StagedDirectory& operator=(const StagedDirectory&) = delete;

  // Where a file of the result is written before commit().
  std::filesystem::path path(const std::string& name) const { return staging_ / name; }
  const std::filesystem::path& staging() const { return staging_; }
  void commit();

 private:
  std::filesystem::path target_;
  std::filesystem::path staging_;
  bool committed_ = false;
};

}  // namespace massreach
