// massreach.demos/1 and massreach.targets/1 (DESIGN.md s.4): valid files round-trip, and every
// class of bad input is refused with the file, the place and what is wrong.
#include <cmath>
#include <filesystem>
#include <limits>
#include <string>

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include "io/json_fields.hpp"
#include "massreach/error.hpp"
#include "massreach/io.hpp"
#include "support.hpp"

using namespace massreach;
using namespace massreach::test;
using Catch::Matchers::Contains;

namespace {

namespace fs = std::filesystem;

const char* const kValidDemos = R"({
  "format": "massreach.demos/1",
  "up": [0, 0, 2],
  "comment": "unknown top-level keys are ignored",
  "demos": [
    {"name": "reach-01", "time": [0.0, 0.5, 1.0],
     "hand": [[0.1, 1.0, 0.2], [0.2, 1.1, 0.3], [0.3, 1.2, 0.4]],
     "shoulder": [0.0, 1.4, 0.0],
     "object": {"position": [0.5, 1.0, 0.5], "orientation": [0, 0, 2, 0]}},
    {"name": "reach-02", "time": [0, 1],
     "hand": [[1, 2, 3], [4, 5, 6]],
     "shoulder": [-1, 1.5, 0],
     "object": {"position": [1, 1, 1]}}
  ]
})";

const char* const kValidTargets = R"({
  "format": "massreach.targets/1",
  "targets": [
    {"object": {"position": [1, 2, 3], "orientation": [0.5, 0.5, 0.5, 0.5]},
     "shoulder": [0, 1.4, 0], "hand": [0.2, 1.0, 0.1],
     "actor": {"position": [4, 0, 5], "orientation": [0, 1, 0, 0]}},
    {"object": {"position": [-1, 0, 1e-3]}}
  ]
})";

nlohmann::json valid_demos() {
  return nlohmann::json::parse(kValidDemos);
}
nlohmann::json valid_targets() {
  return nlohmann::json::parse(kValidTargets);
}

// Reads `text` with `read` and checks that the InputError names the file, `place` and `what`.
template <typename Read>
void check_error(Read read, const std::string& text, const std::string& place,
                 const std::string& what) {
  TempDir dir;
  const fs::path file = write_text(dir / "input.json", text);
  try {
    read(file);
    FAIL("no InputError for: " << text);
  } catch (const InputError& e) {
    CHECK(e.file() == file.string());
    CHECK(e.place() == place);
    CHECK_THAT(e.what(), Contains(file.string()) && Contains(place) && Contains(what));
  }
}

void check_demos_error(const std::string& text, const std::string& place, const std::string& what) {
  check_error(read_demos, text, place, what);
}

void check_targets_error(const std::string& text, const std::string& place,
                         const std::string& what) {
  check_error(read_targets, text, place, what);
}

}  // namespace

TEST_CASE("valid demos round-trip", "[cpu][io]") {
  TempDir dir;
  const DemoSet set = read_demos(write_text(dir / "demos.json", kValidDemos));
  CHECK(set.up == glm::dvec3(0, 0, 1));  // normalised
  REQUIRE(set.demos.size() == 2);
  const Demo& a = set.demos[0];
  CHECK(a.name == "reach-01");
  CHECK(a.time == std::vector<double>{0.0, 0.5, 1.0});
  REQUIRE(a.hand.size() == 3);
  CHECK(a.hand[0] == glm::dvec3(0.1, 1.0, 0.2));
  CHECK(a.hand[2] == glm::dvec3(0.3, 1.2, 0.4));
  CHECK(a.shoulder == glm::dvec3(0.0, 1.4, 0.0));
  CHECK(a.object.position == glm::dvec3(0.5, 1.0, 0.5));
  CHECK(a.object.orientation == glm::dquat(0, 0, 1, 0));  // normalised, w first
  const Demo& b = set.demos[1];
  CHECK(b.name == "reach-02");
  CHECK(b.hand[1] == glm::dvec3(4, 5, 6));
  CHECK(b.object.orientation == glm::dquat(1, 0, 0, 0));  // default identity
}

TEST_CASE("demos default up to +Y", "[cpu][io]") {
  nlohmann::json doc = valid_demos();
  doc.erase("up");
  TempDir dir;
  CHECK(read_demos(write_text(dir / "demos.json", doc.dump())).up == glm::dvec3(0, 1, 0));
}

TEST_CASE("valid targets round-trip", "[cpu][io]") {
  TempDir dir;
  const TargetSet set = read_targets(write_text(dir / "targets.json", kValidTargets));
  REQUIRE(set.targets.size() == 2);
  const Target& a = set.targets[0];
  CHECK(a.object.position == glm::dvec3(1, 2, 3));
  CHECK(a.object.orientation == glm::dquat(0.5, 0.5, 0.5, 0.5));
  REQUIRE(a.shoulder);
  CHECK(*a.shoulder == glm::dvec3(0, 1.4, 0));
  REQUIRE(a.hand);
  CHECK(*a.hand == glm::dvec3(0.2, 1.0, 0.1));
  REQUIRE(a.actor);
  CHECK(a.actor->root_position == glm::dvec3(4, 0, 5));
  CHECK(a.actor->root_orientation == glm::dquat(0, 1, 0, 0));
  const Target& b = set.targets[1];
  CHECK(b.object.position == glm::dvec3(-1, 0, 1e-3));
  CHECK(b.object.orientation == glm::dquat(1, 0, 0, 0));
  CHECK_FALSE(b.shoulder);
  CHECK_FALSE(b.hand);
  CHECK_FALSE(b.actor);
}

TEST_CASE("an unreadable file is refused with its path", "[cpu][io]") {
  TempDir dir;
  const fs::path missing = dir / "no-such-file.json";
  try {
    read_demos(missing);
    FAIL("no error");
  } catch (const InputError& e) {
    CHECK(e.file() == missing.string());
    CHECK_THAT(e.what(), Contains(missing.string()) && Contains("cannot open"));
  }
}

TEST_CASE("a JSON syntax error names the line and column", "[cpu][io]") {
  check_demos_error("{\"format\": \"massreach.demos/1\",\n  \"demos\": [ {\"name\": } ]\n}",
                    "line 2, column 23", "invalid JSON");
}

TEST_CASE("a NaN token is a syntax error at its line and column", "[cpu][io]") {
  check_demos_error("{\"format\": \"massreach.demos/1\",\n\n   \"up\": [NaN, 1, 0]}",
                    "line 3, column 11", "invalid literal");
}

TEST_CASE("a number too large for a double is refused at its position", "[cpu][io]") {
  check_demos_error("{\"format\": \"massreach.demos/1\",\n \"up\": [0, 1e999, 0]}",
                    "line 2, column 12", "does not fit in a finite double");
}

TEST_CASE("a wrong or missing format is refused", "[cpu][io]") {
  nlohmann::json doc = valid_demos();
  SECTION("targets file read as demos") {
    doc["format"] = "massreach.targets/1";
    check_demos_error(doc.dump(), "format",
                      "expected \"massreach.demos/1\", found \"massreach.targets/1\"");
  }
  SECTION("format missing") {
    doc.erase("format");
    check_demos_error(doc.dump(), "format", "required field is missing");
  }
  SECTION("format not a string") {
    doc["format"] = 1;
    check_demos_error(doc.dump(), "format", "expected a string, found a number (1)");
  }
  SECTION("document not an object") {
    check_demos_error("[1, 2]", "top level", "expected an object, found an array of 2");
  }
}

TEST_CASE("a missing field is refused with its path", "[cpu][io]") {
  nlohmann::json doc = valid_demos();
  SECTION("demo shoulder") {
    doc["demos"][1].erase("shoulder");
    check_demos_error(doc.dump(), "demos[1].shoulder", "required field is missing");
  }
  SECTION("demo object position") {
    doc["demos"][0]["object"].erase("position");
    check_demos_error(doc.dump(), "demos[0].object.position", "required field is missing");
  }
  SECTION("demos list") {
    doc.erase("demos");
    check_demos_error(doc.dump(), "demos", "required field is missing");
  }
  SECTION("target object") {
    nlohmann::json t = valid_targets();
    t["targets"][1].erase("object");
    check_targets_error(t.dump(), "targets[1].object", "required field is missing");
  }
  SECTION("target object position") {
    nlohmann::json t = valid_targets();
    t["targets"][0]["object"].erase("position");
    check_targets_error(t.dump(), "targets[0].object.position", "required field is missing");
  }
  SECTION("actor position") {
    nlohmann::json t = valid_targets();
    t["targets"][0]["actor"].erase("position");
    check_targets_error(t.dump(), "targets[0].actor.position", "required field is missing");
  }
}

TEST_CASE("a value of the wrong type is refused", "[cpu][io]") {
  nlohmann::json doc = valid_demos();
  SECTION("time is a string") {
    doc["demos"][0]["time"] = "0, 1";
    check_demos_error(doc.dump(), "demos[0].time", "expected an array, found a string \"0, 1\"");
  }
  SECTION("a time sample is a boolean") {
    doc["demos"][0]["time"][1] = true;
    check_demos_error(doc.dump(), "demos[0].time[1]", "expected a number, found a boolean (true)");
  }
  SECTION("a coordinate is null") {
    doc["demos"][1]["hand"][1][2] = nullptr;
    check_demos_error(doc.dump(), "demos[1].hand[1][2]", "expected a number, found null");
  }
  SECTION("a demo is not an object") {
    doc["demos"][1] = 7;
    check_demos_error(doc.dump(), "demos[1]", "expected an object, found a number (7)");
  }
  SECTION("target object is an array") {
    nlohmann::json t = valid_targets();
    t["targets"][0]["object"] = nlohmann::json::array({1, 2, 3});
    check_targets_error(t.dump(), "targets[0].object", "expected an object, found an array of 3");
  }
}

TEST_CASE("a vector of the wrong length is refused", "[cpu][io]") {
  nlohmann::json doc = valid_demos();
  SECTION("hand sample with 2 numbers") {
    doc["demos"][0]["hand"][2] = {1.0, 2.0};
    check_demos_error(doc.dump(), "demos[0].hand[2]",
                      "expected an array of 3 numbers, found an array of 2");
  }
  SECTION("quaternion with 3 numbers") {
    doc["demos"][0]["object"]["orientation"] = {1.0, 0.0, 0.0};
    check_demos_error(doc.dump(), "demos[0].object.orientation",
                      "expected an array of 4 numbers, found an array of 3");
  }
  SECTION("target hand with 4 numbers") {
    nlohmann::json t = valid_targets();
    t["targets"][0]["hand"] = {1.0, 2.0, 3.0, 4.0};
    check_targets_error(t.dump(), "targets[0].hand",
                        "expected an array of 3 numbers, found an array of 4");
  }
}

TEST_CASE("non-finite numbers are refused by the field readers", "[cpu][io]") {
  // JSON text cannot hold them (see the 1e999 test), but a document built in memory can.
  const json_fields::Context ctx{"limits.json", "joints[1].min"};
  const nlohmann::json inf = std::numeric_limits<double>::infinity();
  CHECK_THROWS_WITH(json_fields::number(inf, ctx), Contains("limits.json") &&
                                                       Contains("joints[1].min") &&
                                                       Contains("expected a finite number"));
  const nlohmann::json v = {0.0, std::nan(""), 1.0};
  CHECK_THROWS_WITH(json_fields::vec3(v, ctx), Contains("joints[1].min[1]"));
}

TEST_CASE("zero directions and zero quaternions are refused", "[cpu][io]") {
  nlohmann::json doc = valid_demos();
  SECTION("up") {
    doc["up"] = {0, 0, 0};
    check_demos_error(doc.dump(), "up", "expected a non-zero direction");
  }
  SECTION("demo object orientation") {
    doc["demos"][1]["object"]["orientation"] = {0, 0, 0, 0};
    check_demos_error(doc.dump(), "demos[1].object.orientation", "found all zeros");
  }
  SECTION("actor orientation") {
    nlohmann::json t = valid_targets();
    t["targets"][0]["actor"]["orientation"] = {0, 0, 0, 0};
    check_targets_error(t.dump(), "targets[0].actor.orientation", "found all zeros");
  }
}

TEST_CASE("tiny and huge directions normalise without underflow or overflow", "[cpu][io]") {
  nlohmann::json doc = valid_demos();
  doc["up"] = {0, 1e-300, 0};
  doc["demos"][0]["object"]["orientation"] = {0, 0, 0, 1e300};
  TempDir dir;
  const DemoSet set = read_demos(write_text(dir / "demos.json", doc.dump()));
  CHECK(set.up == glm::dvec3(0, 1, 0));
  CHECK(set.demos[0].object.orientation == glm::dquat(0, 0, 0, 1));
}

TEST_CASE("empty demo and target lists are refused", "[cpu][io]") {
  nlohmann::json doc = valid_demos();
  doc["demos"] = nlohmann::json::array();
  check_demos_error(doc.dump(), "demos", "expected at least one entry, found an empty array");
  nlohmann::json t = valid_targets();
  t["targets"] = nlohmann::json::array();
  check_targets_error(t.dump(), "targets", "expected at least one entry, found an empty array");
}

TEST_CASE("time must increase strictly", "[cpu][io]") {
  nlohmann::json doc = valid_demos();
  SECTION("repeated sample") {
    doc["demos"][0]["time"] = {0.0, 0.5, 0.5};
    check_demos_error(doc.dump(), "demos[0].time[2]", "expected more than time[1] = 0.5");
  }
  SECTION("going back") {
    doc["demos"][1]["time"] = {1.0, 0.25};
    check_demos_error(doc.dump(), "demos[1].time[1]", "strictly increasing");
  }
}

TEST_CASE("hand samples must match time samples", "[cpu][io]") {
  nlohmann::json doc = valid_demos();
  doc["demos"][0]["hand"].erase(2);
  check_demos_error(doc.dump(), "demos[0].hand",
                    "expected one position per time sample (3), found 2");
}

TEST_CASE("a demo needs at least 2 samples", "[cpu][io]") {
  nlohmann::json doc = valid_demos();
  doc["demos"][1]["time"] = {0.0};
  doc["demos"][1]["hand"] = {{1, 2, 3}};
  check_demos_error(doc.dump(), "demos[1].time", "expected at least 2 samples, found 1");
}

TEST_CASE("demo names are non-empty strings", "[cpu][io]") {
  nlohmann::json doc = valid_demos();
  SECTION("empty") {
    doc["demos"][1]["name"] = "";
    check_demos_error(doc.dump(), "demos[1].name", "expected a non-empty name");
  }
  SECTION("not a string") {
    doc["demos"][0]["name"] = 12;
    check_demos_error(doc.dump(), "demos[0].name", "expected a string, found a number (12)");
  }
}
