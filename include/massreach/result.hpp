#pragma once
// A finished result directory, read through the "job" object of clips.json and the .npy arrays
// only (DESIGN.md s.4): the per-clip entries are not needed, clip offsets follow from the job.
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "massreach/backend.hpp"
#include "massreach/io.hpp"
#include "massreach/plan.hpp"

namespace massreach {

struct ResultJob {
  JobSpec spec;  // how to make the job again
  std::string backend;
  std::string device;
  std::uint64_t clip_count = 0;
  std::uint64_t point_count = 0;
  std::vector<std::string> dofs;  // with IK
};

class ResultReader {
 public:
  // Reads clips.json's job and opens the arrays, checking their shapes against it. Throws
  // InputError naming the file and what is wrong.
  explicit ResultReader(const std::filesystem::path& dir);

  const std::filesystem::path& dir() const { return dir_; }
  const ResultJob& job() const { return job_; }
  // Rows [first_point, first_point + frames) of every array, as doubles and statuses.
  void read(std::uint64_t first_point, std::uint32_t frames, ClipReference& out);

 private:
  std::filesystem::path dir_;
  ResultJob job_;
  std::optional<NpyReader> hand_, joints_, ik_error_, ik_status_;
  std::vector<float> floats_;
  std::vector<std::uint8_t> bytes_;
};

}  // namespace massreach
