#include "io/staged_directory.hpp"

#include <system_error>

#include "massreach/error.hpp"

namespace massreach {

namespace fs = std::filesystem;

StagedDirectory::StagedDirectory(fs::path target) : target_(std::move(target)) {
  if (target_.filename().empty()) target_ = target_.parent_path();
  const bool earlier_result =
      fs::is_directory(target_) && (fs::is_empty(target_) || fs::exists(target_ / "clips.json") ||
                                    fs::exists(target_ / "metrics.json"));
  if (fs::exists(target_) && !earlier_result) {
    throw Error(target_.string() +
                ": exists and is not an earlier massreach result; refusing to replace it");
  }
  staging_ = target_;
  staging_ += ".partial";
  std::error_code ec;
  fs::remove_all(staging_, ec);
  fs::create_directories(staging_, ec);
  if (ec) throw Error(staging_.string() + ": cannot create directory: " + ec.message());
}

StagedDirectory::~StagedDirectory() {
  if (!committed_) {
    std::error_code ec;
    fs::remove_all(staging_, ec);
  }
}

void StagedDirectory::commit() {
  std::error_code ec;
  fs::remove_all(target_, ec);
  fs::rename(staging_, target_, ec);
  if (ec) throw Error(target_.string() + ": cannot move the result into place: " + ec.message());
  committed_ = true;
}

}  // namespace massreach
