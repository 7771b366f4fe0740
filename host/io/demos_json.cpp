// Writing massreach.demos/1 (DESIGN.md s.4), read back by read_demos in json_input.cpp.
#include <cerrno>
#include <cstring>
#include <fstream>
#include <string>
#include <system_error>

#include <nlohmann/json.hpp>

#include "massreach/error.hpp"
#include "massreach/io.hpp"

namespace massreach {

namespace {

nlohmann::json vec3_json(const glm::dvec3& v) {
  return {v.x, v.y, v.z};
}

nlohmann::json quat_json(const glm::dquat& q) {
  return {q.w, q.x, q.y, q.z};
}

nlohmann::json demo_json(const Demo& demo) {
  nlohmann::json hand = nlohmann::json::array();
  for (const glm::dvec3& p : demo.hand) hand.push_back(vec3_json(p));
  nlohmann::json out = {{"name", demo.name},
                        {"time", demo.time},
                        {"hand", hand},
                        {"shoulder", vec3_json(demo.shoulder)},
                        {"object",
                         {{"position", vec3_json(demo.object.position)},
                          {"orientation", quat_json(demo.object.orientation)}}}};
  if (!demo.hand_orientation.empty()) {
    nlohmann::json orientation = nlohmann::json::array();
    for (const glm::dquat& q : demo.hand_orientation) orientation.push_back(quat_json(q));
    out["hand_orientation"] = orientation;
  }
  if (demo.source) {
    out["source"] = {{"file", demo.source->file},
                     {"frames", {demo.source->first_frame, demo.source->last_frame}}};
  }
  return out;
}

}  // namespace

void write_demos(const std::filesystem::path& path, const DemoSet& demos) {
  // One demo per line: small enough to read, and a diff shows which demo changed.
  std::string text = "{\"format\": \"massreach.demos/1\", \"up\": ";
  text += vec3_json(demos.up).dump() + ",\n \"demos\": [\n";
  for (std::size_t i = 0; i < demos.demos.size(); ++i) {
    text += "  " + demo_json(demos.demos[i]).dump() + (i + 1 < demos.demos.size() ? ",\n" : "\n");
  }
  text += "]}\n";

  std::filesystem::path partial = path;
  partial += ".partial";
  const std::string where = "write_demos " + path.string() + ": ";
  {
    std::ofstream out(partial, std::ios::binary | std::ios::trunc);
    if (!out) throw Error(where + "cannot open for writing: " + std::strerror(errno));
    out << text;
    out.flush();
    if (!out) throw Error(where + "write failed: " + std::strerror(errno));
  }
  std::error_code ec;
  std::filesystem::rename(partial, path, ec);
  if (ec) {
    std::filesystem::remove(partial, ec);
    throw Error(where + "cannot rename the finished file into place");
  }
}

}  // namespace massreach
