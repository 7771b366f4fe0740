// BVH reading and writing (Biovision hierarchy: a joint tree, then one line of channel values per
// frame).
#include <algorithm>
#include <array>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iterator>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <system_error>
#include <unordered_set>
#include <vector>

#include "massreach/error.hpp"
#include "massreach/skeleton.hpp"

namespace massreach {

namespace {

struct Token {
  std::string_view text;
  std::uint32_t line = 0;
};

bool is_space(char c) {
  return c == ' ' || c == '\t' || c == '\r' || c == '\n' || c == '\f' || c == '\v';
}

// The text's tokens in turn, split on spaces, tabs and line ends (CR, LF or CRLF), each with its
// line. Scanned on demand: a take is mostly values read once each, and a vector of all of its
// tokens cost reading a 2.6 MB take about as much as the rest (its memory's first touch).
class Tokens {
 public:
  explicit Tokens(std::string_view text) : text_(text) {}

  // The next token without taking it; none at the end.
  const std::optional<Token>& ahead() {
    if (!ahead_ && !ended_) scan();
    return ahead_;
  }
  Token take() {
    const Token t = *ahead();
    ahead_.reset();
    return t;
  }
  // Bytes not yet scanned: an upper bound on the tokens left, twice over.
  std::size_t bytes_left() const { return text_.size() - at_; }
  // The line of the last token scanned (1 for none): at the end, the file's last.
  std::uint32_t last_line() const { return last_line_; }

 private:
  void scan() {
    while (at_ < text_.size()) {
      const char c = text_[at_];
      if (c == '\n') {
        ++line_;
        ++at_;
      } else if (c == '\r') {
        ++line_;
        at_ += (at_ + 1 < text_.size() && text_[at_ + 1] == '\n') ? 2 : 1;
      } else if (is_space(c)) {
        ++at_;
      } else {
        const std::size_t start = at_;
        // Not strchr: it finds a NUL byte (the terminator), which made an empty token forever.
        while (at_ < text_.size() && !is_space(text_[at_])) ++at_;
        ahead_ = Token{text_.substr(start, at_ - start), line_};
        last_line_ = line_;
        return;
      }
    }
    ended_ = true;
  }

  std::string_view text_;
  std::size_t at_ = 0;
  std::uint32_t line_ = 1;
  std::uint32_t last_line_ = 1;
  std::optional<Token> ahead_;
  bool ended_ = false;
};

std::optional<Channel> channel_from(std::string_view name) {
  static constexpr std::array<Channel, 6> all{Channel::Xposition, Channel::Yposition,
                                              Channel::Zposition, Channel::Xrotation,
                                              Channel::Yrotation, Channel::Zrotation};
  for (Channel c : all) {
    if (name == to_string(c)) return c;
  }
  return std::nullopt;
}

class Parser {
 public:
  Parser(std::string file, std::string_view text) : file_(std::move(file)), tokens_(text) {}

  BvhFile parse() {
    BvhFile bvh;
    expect("HIERARCHY");
    expect("ROOT");
    parse_joint(bvh.skeleton, -1, false);
    if (!at_end() && peek().text == "}") {
      fail(peek().line, "unbalanced braces: '}' with no joint open");
    }
    if (!at_end() && peek().text == "ROOT") {
      fail(peek().line, "a second ROOT: massreach reads one skeleton per file");
    }
    expect("MOTION");
    parse_motion(bvh);
    return bvh;
  }

 private:
  [[noreturn]] void fail(std::uint32_t line, const std::string& what) const {
    throw InputError(file_, "line " + std::to_string(line), what);
  }

  bool at_end() { return !tokens_.ahead(); }

  Token peek() {
    if (at_end()) fail(tokens_.last_line(), "truncated file: it ends inside the " + context_);
    return *tokens_.ahead();
  }
  Token next() {
    peek();
    const Token t = tokens_.take();
    previous_line_ = t.line;
    return t;
  }
  // Whether the next token sits on line `line`.
  bool next_is_on(std::uint32_t line) { return !at_end() && tokens_.ahead()->line == line; }
  void expect(std::string_view keyword) {
    const Token t = next();
    if (t.text != keyword) {
      fail(t.line, "unknown keyword \"" + std::string(t.text) + "\" (expected \"" +
                       std::string(keyword) + "\")");
    }
  }
  // A token that must sit on line `line`, the line of the keyword it belongs to.
  Token next_on(std::uint32_t line, const char* what) {
    if (!next_is_on(line)) fail(line, std::string("missing ") + what);
    return next();
  }

  double number(const Token& t, const char* what) const {
    std::string_view s = t.text;
    if (!s.empty() && s.front() == '+') s.remove_prefix(1);
    double v = 0.0;
    const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
    if (ec != std::errc() || end != s.data() + s.size() || s.empty()) {
      fail(t.line, std::string("bad number \"") + std::string(t.text) + "\" for " + what);
    }
    if (!std::isfinite(v)) {
      fail(t.line,
           std::string("value \"") + std::string(t.text) + "\" for " + what + " is not finite");
    }
    return v;
  }

  void parse_joint(Skeleton& skeleton, int parent, bool end_site) {
    Joint joint;
    joint.parent = parent;
    joint.end_site = end_site;
    const std::uint32_t line = previous_line_;
    if (end_site) {
      expect_site(line);
      joint.name = skeleton.joints[parent].name + "_end";
    } else {
      joint.name = std::string(next_on(line, "joint name").text);
    }
    // Only "{" may share the line with the joint name.
    if (next_is_on(line) && peek().text != "{") {
      fail(line, "unexpected \"" + std::string(peek().text) + "\" after the joint name");
    }
    if (!names_.insert(joint.name).second)
      fail(line, "duplicate joint name \"" + joint.name + "\"");
    const std::string outer = context_;
    context_ = "joint \"" + joint.name + "\" (missing '}')";
    expect("{");

    const Token& offset = next();
    if (offset.text != "OFFSET") {
      fail(offset.line,
           "unknown keyword \"" + std::string(offset.text) + "\" (expected \"OFFSET\")");
    }
    for (int k = 0; k < 3; ++k)
      joint.offset[k] = number(next_on(offset.line, "OFFSET value"), "OFFSET");

    const int index = static_cast<int>(skeleton.joints.size());
    joint.first_channel = skeleton.channel_count;
    skeleton.joints.push_back(joint);
    while (true) {
      const Token& t = next();
      if (t.text == "}") break;
      if (t.text == "CHANNELS" && !end_site) {
        parse_channels(skeleton, index, t.line);
      } else if (t.text == "JOINT" && !end_site) {
        parse_joint(skeleton, index, false);
      } else if (t.text == "End" && !end_site) {
        parse_joint(skeleton, index, true);
      } else if (t.text == "MOTION") {
        fail(t.line, "unbalanced braces: MOTION before joint \"" + joint.name + "\" was closed");
      } else {
        fail(t.line, "unknown keyword \"" + std::string(t.text) + "\" in " +
                         (end_site ? "an End Site" : "joint \"" + joint.name + "\""));
      }
    }
    context_ = outer;
  }

  void expect_site(std::uint32_t line) {
    const Token& t = next_on(line, "\"Site\" after \"End\"");
    if (t.text != "Site") fail(line, "unknown keyword \"End " + std::string(t.text) + "\"");
  }

  void parse_channels(Skeleton& skeleton, int index, std::uint32_t line) {
    Joint& joint = skeleton.joints[index];
    if (!joint.channels.empty()) fail(line, "second CHANNELS line in joint \"" + joint.name + "\"");
    if (skeleton.joints.size() != static_cast<std::size_t>(index) + 1) {
      // Channel order in a frame follows the hierarchy, so a joint's channels precede its children.
      fail(line, "CHANNELS after a child joint of \"" + joint.name + "\"");
    }
    const Token& count_token = next_on(line, "channel count");
    const double count = number(count_token, "the channel count");
    if (count != std::floor(count) || count < 0 || count > 6) {
      fail(line, "channel count " + std::string(count_token.text) + " is not 0 to 6");
    }
    while (next_is_on(line)) {
      const Token t = next();
      const std::optional<Channel> c = channel_from(t.text);
      if (!c) fail(line, "unknown channel \"" + std::string(t.text) + "\"");
      for (Channel seen : joint.channels) {
        if (seen == *c) fail(line, "channel " + std::string(t.text) + " listed twice");
      }
      joint.channels.push_back(*c);
    }
    if (joint.channels.size() != static_cast<std::size_t>(count)) {
      fail(line, "CHANNELS says " + std::string(count_token.text) + " but names " +
                     std::to_string(joint.channels.size()));
    }
    skeleton.channel_count += static_cast<std::uint32_t>(joint.channels.size());
  }

  void parse_motion(BvhFile& bvh) {
    context_ = "MOTION header";
    const Token& frames = next();
    if (frames.text != "Frames:") {
      fail(frames.line,
           "unknown keyword \"" + std::string(frames.text) + "\" (expected \"Frames:\")");
    }
    const Token& count_token = next_on(frames.line, "frame count");
    const double count = number(count_token, "Frames:");
    if (count != std::floor(count) || count < 0 || count > 1e15) {
      fail(frames.line, "bad frame count \"" + std::string(count_token.text) + "\"");
    }
    const Token& frame = next();
    if (frame.text != "Frame") {
      fail(frame.line,
           "unknown keyword \"" + std::string(frame.text) + "\" (expected \"Frame Time:\")");
    }
    const Token& time = next_on(frame.line, "\"Time:\"");
    if (time.text != "Time:")
      fail(frame.line, "unknown keyword \"Frame " + std::string(time.text) + "\"");
    const double frame_time = number(next_on(frame.line, "frame time"), "Frame Time:");
    if (frame_time <= 0.0) fail(frame.line, "frame time must be positive");

    Motion& motion = bvh.motion;
    const std::uint32_t width = bvh.skeleton.channel_count;
    motion.frame_time = frame_time;
    motion.frame_count = static_cast<std::uint64_t>(count);
    // Frames without channels have empty rows, which leave no trace to count.
    if (width == 0) {
      if (!at_end()) fail(peek().line, "motion values but the skeleton has no channels");
      return;
    }
    // A header may claim more than the file holds: reserve no more than the values left (each
    // takes a character and a space at least).
    motion.values.reserve(
        std::min<std::uint64_t>(motion.frame_count * width, tokens_.bytes_left() / 2 + 1));
    // Rows past the count that Frames: claims are checked but dropped, as assimp does:
    // Boxing_Toes.bvh holds one row more than it claims.
    std::uint64_t f = 0;
    while (!at_end()) {
      const std::uint32_t line = peek().line;
      std::uint32_t found = 0;
      const std::string what = "frame " + std::to_string(f);
      while (next_is_on(line)) {
        const double v = number(next(), what.c_str());
        if (f < motion.frame_count) motion.values.push_back(v);
        ++found;
      }
      if (found != width) {
        fail(line, "frame " + std::to_string(f) + " has " + std::to_string(found) +
                       " values, expected " + std::to_string(width));
      }
      ++f;
    }
    if (f < motion.frame_count) {
      fail(frames.line, "Frames: claims " + std::to_string(motion.frame_count) +
                            " frames but the file holds " + std::to_string(f));
    }
  }

  std::string file_;
  Tokens tokens_;
  std::uint32_t previous_line_ = 1;  // the line of the token next() returned last
  std::string context_ = "HIERARCHY";
  std::unordered_set<std::string> names_;
};

struct FileCloser {
  void operator()(std::FILE* f) const { std::fclose(f); }
};

void append_number(std::string& out, double v) {
  std::array<char, 32> buf{};
  // %.9g: nine significant digits keep what BVH files hold and round-trip every value we write.
  const auto r =
      std::to_chars(buf.data(), buf.data() + buf.size(), v, std::chars_format::general, 9);
  out.append(buf.data(), r.ptr);
}

void check_writable(const std::filesystem::path& path, const Skeleton& skeleton,
                    const Motion& motion) {
  const std::string where = "write_bvh " + path.string() + ": ";
  std::uint32_t channels = 0;
  int roots = 0;
  for (std::size_t j = 0; j < skeleton.joints.size(); ++j) {
    const Joint& joint = skeleton.joints[j];
    if (joint.parent < 0) ++roots;
    if (joint.parent >= static_cast<int>(j))
      throw Error(where + "joint " + joint.name + " comes before its parent");
    if (joint.name.empty() || joint.name.find_first_of(" \t\r\n") != std::string::npos) {
      throw Error(where + "joint name \"" + joint.name + "\" is empty or holds white space");
    }
    if (joint.end_site && !joint.channels.empty())
      throw Error(where + "end site " + joint.name + " has channels");
    if (joint.parent >= 0 && skeleton.joints[joint.parent].end_site) {
      throw Error(where + "end site " + skeleton.joints[joint.parent].name + " has children");
    }
    if (!std::isfinite(joint.offset.x) || !std::isfinite(joint.offset.y) ||
        !std::isfinite(joint.offset.z)) {
      throw Error(where + "joint " + joint.name + " has a non-finite offset");
    }
    channels += static_cast<std::uint32_t>(joint.channels.size());
  }
  if (roots != 1 || skeleton.joints.empty() || skeleton.joints[0].parent != -1) {
    throw Error(where + "the skeleton needs exactly one root, first");
  }
  if (channels != skeleton.channel_count)
    throw Error(where + "channel_count does not match the joints");
  if (motion.values.size() != motion.frame_count * skeleton.channel_count) {
    throw Error(where + "motion holds " + std::to_string(motion.values.size()) +
                " values, expected " + std::to_string(motion.frame_count * skeleton.channel_count));
  }
  if (!(motion.frame_time > 0.0) || !std::isfinite(motion.frame_time)) {
    throw Error(where + "frame time must be positive");
  }
  for (std::size_t i = 0; i < motion.values.size(); ++i) {
    if (!std::isfinite(motion.values[i])) {
      throw Error(where + "frame " + std::to_string(i / skeleton.channel_count) +
                  " holds a non-finite value");
    }
  }
}

// Writes joint j and its subtree; returns the next channel index, which must follow the hierarchy
// (depth first, children in index order) for the motion rows to line up.
std::uint32_t write_joint(std::string& out, const Skeleton& skeleton,
                          const std::vector<std::vector<int>>& children, int j, int depth,
                          std::uint32_t channel, const std::string& where) {
  const Joint& joint = skeleton.joints[j];
  const std::string indent(static_cast<std::size_t>(depth), '\t');
  if (joint.end_site) {
    out += indent + "End Site\n";
  } else {
    out += indent + (joint.parent < 0 ? "ROOT " : "JOINT ") + joint.name + "\n";
  }
  out += indent + "{\n" + indent + "\tOFFSET";
  for (int k = 0; k < 3; ++k) {
    out += ' ';
    append_number(out, joint.offset[k]);
  }
  out += '\n';
  if (!joint.end_site) {
    if (!joint.channels.empty() && joint.first_channel != channel) {
      throw Error(where + "channels of joint " + joint.name + " are not in hierarchy order");
    }
    out += indent + "\tCHANNELS " + std::to_string(joint.channels.size());
    for (Channel c : joint.channels) out += std::string(" ") + to_string(c);
    out += '\n';
    channel += static_cast<std::uint32_t>(joint.channels.size());
  }
  for (int c : children[j])
    channel = write_joint(out, skeleton, children, c, depth + 1, channel, where);
  out += indent + "}\n";
  return channel;
}

}  // namespace

const char* to_string(Channel channel) {
  switch (channel) {
    case Channel::Xposition:
      return "Xposition";
    case Channel::Yposition:
      return "Yposition";
    case Channel::Zposition:
      return "Zposition";
    case Channel::Xrotation:
      return "Xrotation";
    case Channel::Yrotation:
      return "Yrotation";
    case Channel::Zrotation:
      return "Zrotation";
  }
  return "unknown";
}

BvhFile read_bvh(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path.string(), "line 0", "cannot open the file");
  // Read whole in one go where the stream tells its size; one that cannot (a pipe) to its end.
  std::string text;
  const std::streamoff size = in.seekg(0, std::ios::end) ? std::streamoff(in.tellg()) : -1;
  in.clear();
  in.seekg(0);  // back to the start, where the stream can seek (a pipe's position never moved)
  in.clear();
  if (size > 0) {
    text.resize(static_cast<std::size_t>(size));
    in.read(text.data(), size);
    text.resize(static_cast<std::size_t>(in.gcount()));
  } else {
    text.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }
  if (in.bad()) throw InputError(path.string(), "line 0", "cannot read the file");
  return Parser(path.string(), text).parse();
}

void write_bvh(const std::filesystem::path& path, const Skeleton& skeleton, const Motion& motion) {
  check_writable(path, skeleton, motion);
  const std::string where = "write_bvh " + path.string() + ": ";
  std::vector<std::vector<int>> children(skeleton.joints.size());
  for (std::size_t j = 1; j < skeleton.joints.size(); ++j) {
    children[skeleton.joints[j].parent].push_back(static_cast<int>(j));
  }
  std::string out = "HIERARCHY\n";
  write_joint(out, skeleton, children, 0, 0, 0, where);
  out += "MOTION\nFrames: " + std::to_string(motion.frame_count) + "\nFrame Time: ";
  append_number(out, motion.frame_time);
  out += '\n';

  std::unique_ptr<std::FILE, FileCloser> file(std::fopen(path.string().c_str(), "wb"));
  if (!file) throw Error(where + "cannot open for writing: " + std::strerror(errno));
  const auto put = [&](const std::string& s) {
    if (std::fwrite(s.data(), 1, s.size(), file.get()) != s.size()) {
      throw Error(where + "write failed: " + std::strerror(errno));
    }
  };
  put(out);
  // One frame per line, flushed in blocks so a long motion needs bounded memory.
  const std::size_t width = skeleton.channel_count;
  out.clear();
  for (std::uint64_t f = 0; f < motion.frame_count; ++f) {
    for (std::size_t c = 0; c < width; ++c) {
      if (c > 0) out += ' ';
      append_number(out, motion.values[f * width + c]);
    }
    out += '\n';
    if (out.size() > (1u << 20)) {
      put(out);
      out.clear();
    }
  }
  put(out);
  if (std::fflush(file.get()) != 0) throw Error(where + "write failed: " + std::strerror(errno));
  if (std::fclose(file.release()) != 0)
    throw Error(where + "close failed: " + std::strerror(errno));
}

}  // namespace massreach
