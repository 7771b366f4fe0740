// Reading massreach.demos/1 and massreach.targets/1 (DESIGN.md s.4), and the field helpers of
// io/json_fields.hpp that every massreach JSON reader shares.
#include <algorithm>
#include <array>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>
#include <vector>

#include "io/json_fields.hpp"
#include "massreach/error.hpp"
#include "massreach/io.hpp"

namespace massreach::json_fields {

namespace {

using nlohmann::json;

// Builds the document like nlohmann's own parser, but keeps the byte offset of a failure: the
// DOM parser reports an out-of-range number ("1e999") without any position.
class DomBuilder final : public nlohmann::json_sax<json> {
 public:
  json root;
  bool failed = false;
  std::size_t error_byte = 0;
  std::string error_token;
  std::string error_what;
  int error_id = 0;

  bool null() override { return add(nullptr); }
  bool boolean(bool value) override { return add(value); }
  bool number_integer(number_integer_t value) override { return add(value); }
  bool number_unsigned(number_unsigned_t value) override { return add(value); }
  bool number_float(number_float_t value, const string_t&) override { return add(value); }
  bool string(string_t& value) override { return add(std::move(value)); }
  bool binary(binary_t& value) override { return add(std::move(value)); }
  bool start_object(std::size_t) override { return open(json::object()); }
  bool key(string_t& value) override {
    key_ = std::move(value);
    return true;
  }
  bool end_object() override { return close(); }
  bool start_array(std::size_t) override { return open(json::array()); }
  bool end_array() override { return close(); }
  bool parse_error(std::size_t byte, const std::string& last_token,
                   const json::exception& ex) override {
    failed = true;
    error_byte = byte;
    error_token = last_token;
    error_what = ex.what();
    error_id = ex.id;
    return false;
  }

 private:
  // Containers still open, innermost last. Their addresses are stable: only the innermost one
  // grows, and growing moves its children, none of which is open.
  std::vector<json*> open_;
  std::string key_;

  json* place(json value) {
    if (open_.empty()) {
      root = std::move(value);
      return &root;
    }
    json& parent = *open_.back();
    if (parent.is_array()) {
      parent.push_back(std::move(value));
      return &parent.back();
    }
    json& slot = parent[key_];
    slot = std::move(value);
    return &slot;
  }
  bool add(json value) {
    place(std::move(value));
    return true;
  }
  bool open(json container) {
    open_.push_back(place(std::move(container)));
    return true;
  }
  bool close() {
    open_.pop_back();
    return true;
  }
};

// nlohmann counts the character it stopped at, so `byte` is 1-based.
std::string line_column(std::string_view text, std::size_t byte) {
  const std::size_t at = std::min(byte == 0 ? 0 : byte - 1, text.size());
  const std::string_view before = text.substr(0, at);
  const auto line = 1 + std::count(before.begin(), before.end(), '\n');
  const std::size_t newline = before.rfind('\n');
  const std::size_t column = newline == std::string_view::npos ? at + 1 : at - newline;
  return "line " + std::to_string(line) + ", column " + std::to_string(column);
}

// nlohmann's messages carry "[json.exception.parse_error.101] parse error at line 1, column 5: "
// before the useful part; the position is already in the place.
std::string strip_nlohmann_prefix(const std::string& what) {
  std::string rest = what;
  if (const auto bracket = rest.find("] ");
      rest.starts_with("[json.exception.") && bracket != std::string::npos) {
    rest = rest.substr(bracket + 2);
  }
  if (rest.starts_with("parse error")) {
    if (const auto colon = rest.find(": "); colon != std::string::npos) {
      rest = rest.substr(colon + 2);
    }
  }
  return rest;
}

std::string read_text(const std::filesystem::path& path) {
  const std::string file = path.string();
  const std::unique_ptr<std::FILE, int (*)(std::FILE*)> stream(std::fopen(file.c_str(), "rb"),
                                                               &std::fclose);
  if (!stream) throw InputError(file, "file", std::string("cannot open: ") + std::strerror(errno));
  std::string text;
  char buffer[1 << 16];
  std::size_t got = 0;
  while ((got = std::fread(buffer, 1, sizeof buffer, stream.get())) > 0) text.append(buffer, got);
  if (std::ferror(stream.get())) {
    throw InputError(file, "file", std::string("cannot read: ") + std::strerror(errno));
  }
  return text;
}

const char* type_name(json::value_t type) {
  switch (type) {
    case json::value_t::object:
      return "an object";
    case json::value_t::array:
      return "an array";
    case json::value_t::string:
      return "a string";
    case json::value_t::boolean:
      return "a boolean";
    case json::value_t::number_integer:
    case json::value_t::number_unsigned:
    case json::value_t::number_float:
      return "a number";
    case json::value_t::null:
      return "null";
    default:
      return "an unsupported value";
  }
}

}  // namespace

Context Context::field(std::string_view key) const {
  return {file, path.empty() ? std::string(key) : path + "." + std::string(key)};
}

Context Context::index(std::size_t i) const {
  return {file, path + "[" + std::to_string(i) + "]"};
}

std::string Context::place() const {
  return path.empty() ? "top level" : path;
}

void Context::fail(const std::string& what) const {
  throw InputError(file, place(), what);
}

json parse_file(const std::filesystem::path& path) {
  const std::string text = read_text(path);
  DomBuilder builder;
  json::sax_parse(text, &builder);
  if (builder.failed) {
    std::size_t byte = builder.error_byte;
    std::string what = "invalid JSON: " + strip_nlohmann_prefix(builder.error_what);
    // 406 is "number overflow": the lexer stands on the number's last character; point at its
    // first instead, and say why a valid-looking number is refused.
    if (builder.error_id == 406) {
      byte -= std::min(byte, builder.error_token.empty() ? 0 : builder.error_token.size() - 1);
      what += " (it does not fit in a finite double)";
    }
    throw InputError(path.string(), line_column(text, byte), what);
  }
  return std::move(builder.root);
}

void require_format(const json& doc, std::string_view format, const Context& root) {
  const std::string found = string(require(doc, "format", root), root.field("format"));
  if (found != format) {
    root.field("format").fail("expected \"" + std::string(format) + "\", found \"" + found + "\"");
  }
}

json parse_document(const std::filesystem::path& path, std::string_view format) {
  json doc = parse_file(path);
  require_format(doc, format, Context{path.string(), {}});
  return doc;
}

std::string describe(const json& value) {
  constexpr std::size_t kShown = 40;
  switch (value.type()) {
    case json::value_t::array:
      return "an array of " + std::to_string(value.size());
    case json::value_t::string: {
      const auto& s = value.get_ref<const std::string&>();
      return "a string \"" + (s.size() > kShown ? s.substr(0, kShown) + "..." : s) + "\"";
    }
    case json::value_t::boolean:
    case json::value_t::number_integer:
    case json::value_t::number_unsigned:
    case json::value_t::number_float:
      return std::string(type_name(value.type())) + " (" + value.dump() + ")";
    default:
      return type_name(value.type());
  }
}

const json& object(const json& value, const Context& ctx) {
  if (!value.is_object()) ctx.fail("expected an object, found " + describe(value));
  return value;
}

const json& array(const json& value, const Context& ctx) {
  if (!value.is_array()) ctx.fail("expected an array, found " + describe(value));
  return value;
}

const json* optional(const json& value, std::string_view key, const Context& ctx) {
  const json& obj = object(value, ctx);
  const auto it = obj.find(key);
  return it == obj.end() ? nullptr : &*it;
}

void only_fields(const json& value, std::initializer_list<std::string_view> known,
                 const Context& ctx) {
  for (const auto& item : object(value, ctx).items()) {
    if (std::find(known.begin(), known.end(), item.key()) != known.end()) continue;
    std::string expected;
    for (const std::string_view k : known) {
      expected += (expected.empty() ? "" : ", ") + std::string(k);
    }
    ctx.field(item.key()).fail("unknown field (expected one of: " + expected + ")");
  }
}

const json& require(const json& value, std::string_view key, const Context& ctx) {
  const json* found = optional(value, key, ctx);
  if (!found) ctx.field(key).fail("required field is missing");
  return *found;
}

double number(const json& value, const Context& ctx) {
  if (!value.is_number()) ctx.fail("expected a number, found " + describe(value));
  const double x = value.get<double>();
  if (!std::isfinite(x)) ctx.fail("expected a finite number, found " + value.dump());
  return x;
}

std::string string(const json& value, const Context& ctx) {
  if (!value.is_string()) ctx.fail("expected a string, found " + describe(value));
  return value.get<std::string>();
}

namespace {

template <std::size_t N>
std::array<double, N> numbers(const json& value, const Context& ctx) {
  if (!value.is_array() || value.size() != N) {
    ctx.fail("expected an array of " + std::to_string(N) + " numbers, found " + describe(value));
  }
  std::array<double, N> out{};
  for (std::size_t i = 0; i < N; ++i) out[i] = number(value[i], ctx.index(i));
  return out;
}

}  // namespace

glm::dvec3 vec3(const json& value, const Context& ctx) {
  const auto v = numbers<3>(value, ctx);
  return {v[0], v[1], v[2]};
}

glm::dquat quaternion(const json& value, const Context& ctx) {
  const auto q = numbers<4>(value, ctx);
  // Scale by the largest component first, so that the squared norm neither overflows nor
  // underflows for any finite input.
  const double largest = std::max({std::abs(q[0]), std::abs(q[1]), std::abs(q[2]), std::abs(q[3])});
  if (largest == 0.0) ctx.fail("expected a rotation quaternion [w, x, y, z], found all zeros");
  return glm::normalize(glm::dquat(q[0] / largest, q[1] / largest, q[2] / largest, q[3] / largest));
}

ObjectPose read_pose(const json& value, const Context& ctx) {
  ObjectPose pose;
  pose.position = vec3(require(value, "position", ctx), ctx.field("position"));
  if (const json* q = optional(value, "orientation", ctx)) {
    pose.orientation = quaternion(*q, ctx.field("orientation"));
  }
  return pose;
}

}  // namespace massreach::json_fields

namespace massreach {

namespace {

using nlohmann::json;
namespace jf = json_fields;

const json& nonempty_array(const json& value, const jf::Context& ctx) {
  if (jf::array(value, ctx).empty()) ctx.fail("expected at least one entry, found an empty array");
  return value;
}

using json_fields::read_pose;

glm::dvec3 read_up(const json& value, const jf::Context& ctx) {
  const glm::dvec3 up = jf::vec3(value, ctx);
  // As for quaternions: scale first so that glm::normalize cannot overflow or underflow.
  const double largest = std::max({std::abs(up.x), std::abs(up.y), std::abs(up.z)});
  if (largest == 0.0) ctx.fail("expected a non-zero direction, found [0, 0, 0]");
  return glm::normalize(up / largest);
}

// A frame number: a whole number that a double holds exactly.
std::uint64_t read_frame(const json& value, const jf::Context& ctx) {
  const double x = jf::number(value, ctx);
  if (x < 0.0 || x != std::floor(x) || x > 9007199254740992.0) {
    ctx.fail("expected a frame number (a whole number >= 0), found " + value.dump());
  }
  return static_cast<std::uint64_t>(x);
}

DemoSource read_source(const json& value, const jf::Context& ctx) {
  jf::only_fields(value, {"file", "frames"}, ctx);
  DemoSource source;
  const jf::Context file_ctx = ctx.field("file");
  source.file = jf::string(jf::require(value, "file", ctx), file_ctx);
  if (source.file.empty()) file_ctx.fail("expected a non-empty file name, found \"\"");
  const jf::Context frames_ctx = ctx.field("frames");
  const json& frames = jf::require(value, "frames", ctx);
  if (!frames.is_array() || frames.size() != 2) {
    frames_ctx.fail("expected [first, last] frame numbers, found " + jf::describe(frames));
  }
  source.first_frame = read_frame(frames[0], frames_ctx.index(0));
  source.last_frame = read_frame(frames[1], frames_ctx.index(1));
  if (source.last_frame <= source.first_frame) {
    frames_ctx.index(1).fail("expected a last frame after the first (" +
                             std::to_string(source.first_frame) + "), found " +
                             std::to_string(source.last_frame));
  }
  return source;
}

Demo read_demo(const json& value, const jf::Context& ctx) {
  Demo demo;
  const jf::Context name_ctx = ctx.field("name");
  demo.name = jf::string(jf::require(value, "name", ctx), name_ctx);
  if (demo.name.empty()) name_ctx.fail("expected a non-empty name, found \"\"");

  const jf::Context time_ctx = ctx.field("time");
  const json& time = jf::array(jf::require(value, "time", ctx), time_ctx);
  if (time.size() < 2) {
    time_ctx.fail("expected at least 2 samples, found " + std::to_string(time.size()));
  }
  demo.time.reserve(time.size());
  for (std::size_t i = 0; i < time.size(); ++i) {
    const double t = jf::number(time[i], time_ctx.index(i));
    if (i > 0 && !(t > demo.time.back())) {
      time_ctx.index(i).fail("time must be strictly increasing: expected more than time[" +
                             std::to_string(i - 1) + "] = " + json(demo.time.back()).dump() +
                             ", found " + json(t).dump());
    }
    demo.time.push_back(t);
  }

  const jf::Context hand_ctx = ctx.field("hand");
  const json& hand = jf::array(jf::require(value, "hand", ctx), hand_ctx);
  if (hand.size() != time.size()) {
    hand_ctx.fail("expected one position per time sample (" + std::to_string(time.size()) +
                  "), found " + std::to_string(hand.size()));
  }
  demo.hand.reserve(hand.size());
  for (std::size_t i = 0; i < hand.size(); ++i) {
    demo.hand.push_back(jf::vec3(hand[i], hand_ctx.index(i)));
  }

  demo.shoulder = jf::vec3(jf::require(value, "shoulder", ctx), ctx.field("shoulder"));
  demo.object = read_pose(jf::require(value, "object", ctx), ctx.field("object"));

  if (const json* orientation = jf::optional(value, "hand_orientation", ctx)) {
    const jf::Context orientation_ctx = ctx.field("hand_orientation");
    if (jf::array(*orientation, orientation_ctx).size() != time.size()) {
      orientation_ctx.fail("expected one rotation per time sample (" + std::to_string(time.size()) +
                           "), found " + std::to_string(orientation->size()));
    }
    demo.hand_orientation.reserve(orientation->size());
    for (std::size_t i = 0; i < orientation->size(); ++i) {
      demo.hand_orientation.push_back(jf::quaternion((*orientation)[i], orientation_ctx.index(i)));
    }
  }
  if (const json* source = jf::optional(value, "source", ctx)) {
    demo.source = read_source(*source, ctx.field("source"));
  }
  return demo;
}

Target read_target(const json& value, const jf::Context& ctx) {
  Target target;
  target.object = read_pose(jf::require(value, "object", ctx), ctx.field("object"));
  if (const json* s = jf::optional(value, "shoulder", ctx)) {
    target.shoulder = jf::vec3(*s, ctx.field("shoulder"));
  }
  if (const json* h = jf::optional(value, "hand", ctx)) {
    target.hand = jf::vec3(*h, ctx.field("hand"));
  }
  if (const json* a = jf::optional(value, "actor", ctx)) {
    const ObjectPose root = read_pose(*a, ctx.field("actor"));
    target.actor = Actor{root.position, root.orientation};
  }
  return target;
}

}  // namespace

DemoSet read_demos(const std::filesystem::path& path) {
  const jf::Context root{path.string(), {}};
  const json doc = jf::parse_document(path, "massreach.demos/1");
  DemoSet set;
  if (const json* up = jf::optional(doc, "up", root)) set.up = read_up(*up, root.field("up"));
  const jf::Context demos_ctx = root.field("demos");
  const json& demos = nonempty_array(jf::require(doc, "demos", root), demos_ctx);
  set.demos.reserve(demos.size());
  for (std::size_t i = 0; i < demos.size(); ++i) {
    set.demos.push_back(read_demo(demos[i], demos_ctx.index(i)));
  }
  return set;
}

TargetSet read_targets(const std::filesystem::path& path) {
  const jf::Context root{path.string(), {}};
  const json doc = jf::parse_document(path, "massreach.targets/1");
  TargetSet set;
  const jf::Context targets_ctx = root.field("targets");
  const json& targets = nonempty_array(jf::require(doc, "targets", root), targets_ctx);
  set.targets.reserve(targets.size());
  for (std::size_t i = 0; i < targets.size(); ++i) {
    set.targets.push_back(read_target(targets[i], targets_ctx.index(i)));
  }
  return set;
}

}  // namespace massreach
