#pragma once
// Validated reading of JSON fields for every massreach JSON input (demos, targets, chain limits).
// Each function either returns the value or throws InputError naming the file, the field path
// ("demos[2].hand[17]") and what was expected versus found.
#include <cstddef>
#include <filesystem>
#include <initializer_list>
#include <string>
#include <string_view>

#include <glm/gtc/quaternion.hpp>
#include <glm/vec3.hpp>
#include <nlohmann/json.hpp>

#include "massreach/job.hpp"

namespace massreach::json_fields {

// Where a value sits: the file it came from and its path from the document root.
struct Context {
  std::string file;
  std::string path;  // empty at the root

  Context field(std::string_view key) const;  // path.key
  Context index(std::size_t i) const;         // path[i]
  std::string place() const;                  // the path, or "top level" at the root
  [[noreturn]] void fail(const std::string& what) const;
};

// Reads and parses a whole file. Syntax errors, including numbers too large for a double, are
// reported at "line L, column C".
nlohmann::json parse_file(const std::filesystem::path& path);
// The root's "format" field must be the string `format`.
void require_format(const nlohmann::json& doc, std::string_view format, const Context& root);
// parse_file, then require_format.
nlohmann::json parse_document(const std::filesystem::path& path, std::string_view format);

// How a value looks in a message: "a string \"x\"", "an array of 2", "null", ...
std::string describe(const nlohmann::json& value);

// `value` must be an object; `ctx` is its context. require() fails when `key` is absent,
// optional() returns nullptr then.
const nlohmann::json& require(const nlohmann::json& value, std::string_view key,
                              const Context& ctx);
const nlohmann::json* optional(const nlohmann::json& value, std::string_view key,
                               const Context& ctx);
// `value` must be an object with no keys outside `known`; the first other key fails at its own
// path: "unknown field (expected one of: format, dofs)".
void only_fields(const nlohmann::json& value, std::initializer_list<std::string_view> known,
                 const Context& ctx);

const nlohmann::json& object(const nlohmann::json& value, const Context& ctx);
const nlohmann::json& array(const nlohmann::json& value, const Context& ctx);
double number(const nlohmann::json& value, const Context& ctx);  // finite
std::string string(const nlohmann::json& value, const Context& ctx);
glm::dvec3 vec3(const nlohmann::json& value, const Context& ctx);  // [x, y, z], finite
// [w, x, y, z], finite and not all zero; returned normalised.
glm::dquat quaternion(const nlohmann::json& value, const Context& ctx);
// {"position": [x, y, z], "orientation": [w, x, y, z] (optional, identity)}.
ObjectPose read_pose(const nlohmann::json& value, const Context& ctx);

}  // namespace massreach::json_fields
