#pragma once
// Small JSON documents written whole (sequence clips.json, experiment metrics.json).
#include <filesystem>

#include <nlohmann/json.hpp>

namespace massreach {

// Writes `doc` indented, one field per line; throws Error naming the file when writing fails.
void write_json(const std::filesystem::path& path, const nlohmann::json& doc);

}  // namespace massreach
