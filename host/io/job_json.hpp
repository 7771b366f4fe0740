#pragma once
// How a job was made, in clips.json's "job" object: written by run_job, read back by the result
// reader, so that `massreach verify DIR` makes the same job again (host/io/result_reader.cpp).
#include <filesystem>
#include <string>

#include <nlohmann/json.hpp>

#include "massreach/plan.hpp"

namespace massreach {

// Adds the spec's fields to `job`: input files as absolute paths ("(built-in)" for the built-in
// data), skeleton and its units, chain (the joint names it resolved to, `chain_names` when
// given), limits file, IK on or off and its settings.
void record_job_spec(const JobSpec& spec, const std::string& chain_names, nlohmann::json& job);

// The IK settings as clips.json records them (`job.ik_settings`, for retarget and sequence
// results): the orientation fields only for an orientation-aware solve.
nlohmann::json ik_settings_record(const IkSettings& settings);

// The spec recorded in `job` (from `file`); a field missing or wrong throws InputError naming it.
JobSpec read_job_spec(const nlohmann::json& job, const std::string& file);

// A retarget result's clips.json (massreach.clips/2), parsed. A sequence's (massreach.clips/1) is
// refused as what it is: its reaches each start from the last one's end, not a demos x targets
// job that verify, compare or merge can take clip by clip.
nlohmann::json read_clips_document(const std::filesystem::path& file);

}  // namespace massreach
