// NumPy .npy format version 1.0, so that numpy.load(path, mmap_mode="r") opens any result.
#include <algorithm>
#include <bit>
#include <cctype>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <system_error>
#include <vector>

#include "massreach/error.hpp"
#include "massreach/io.hpp"

namespace massreach {

// Elements are written and read as raw bytes: they must already be little-endian IEEE floats.
static_assert(std::endian::native == std::endian::little);
static_assert(std::numeric_limits<float>::is_iec559 && sizeof(float) == 4);

namespace {

constexpr char kMagic[] = "\x93NUMPY";
constexpr std::size_t kMagicSize = sizeof kMagic - 1;
constexpr std::size_t kPreambleSize = kMagicSize + 2 + 2;  // magic, version, header length
constexpr std::size_t kAlignment = 64;

struct TypeInfo {
  NpyType type;
  const char* descr;
  std::size_t size;
};
constexpr TypeInfo kTypes[] = {{NpyType::Float32, "<f4", 4},
                               {NpyType::UInt8, "|u1", 1},
                               {NpyType::UInt32, "<u4", 4},
                               {NpyType::UInt64, "<u8", 8}};

const TypeInfo& info(NpyType type) {
  return kTypes[static_cast<std::size_t>(type)];
}
std::size_t item_size(NpyType type) {
  return info(type).size;
}
const char* descr(NpyType type) {
  return info(type).descr;
}

// The product of `shape`, or nothing when it does not fit in 64 bits.
std::optional<std::uint64_t> element_count(const std::vector<std::uint64_t>& shape) {
  std::uint64_t count = 1;
  for (const std::uint64_t dim : shape) {
    if (dim != 0 && count > std::numeric_limits<std::uint64_t>::max() / dim) return std::nullopt;
    count *= dim;
  }
  return count;
}

std::string shape_literal(const std::vector<std::uint64_t>& shape) {
  std::string out = "(";
  for (std::size_t i = 0; i < shape.size(); ++i) {
    if (i > 0) out += ", ";
    out += std::to_string(shape[i]);
  }
  if (shape.size() == 1) out += ',';  // Python's 1-tuple
  return out + ")";
}

[[noreturn]] void fail_io(const std::filesystem::path& path, const std::string& what) {
  throw Error(path.string() + ": " + what + ": " + std::strerror(errno));
}

using File = std::unique_ptr<std::FILE, int (*)(std::FILE*)>;

// A strict reader of the header dict that NumPy writes:
// {'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }
class HeaderParser {
 public:
  HeaderParser(std::string_view text, const std::string& file) : text_(text), file_(file) {}

  void parse(NpyType& type, std::vector<std::uint64_t>& shape) {
    bool have_descr = false, have_order = false, have_shape = false;
    expect('{');
    while (!take('}')) {
      const std::string key = quoted();
      expect(':');
      if (key == "descr" && !have_descr) {
        const std::string d = quoted();
        const auto known = std::find_if(std::begin(kTypes), std::end(kTypes),
                                        [&](const TypeInfo& t) { return d == t.descr; });
        if (known == std::end(kTypes)) {
          fail("unsupported descr '" + d + "' (massreach reads '<f4', '|u1', '<u4' and '<u8')");
        }
        type = known->type;
        have_descr = true;
      } else if (key == "fortran_order" && !have_order) {
        if (word() != "False") fail("fortran_order must be False: only C order is supported");
        have_order = true;
      } else if (key == "shape" && !have_shape) {
        shape = tuple();
        have_shape = true;
      } else {
        fail("unexpected or repeated key '" + key + "'");
      }
      if (!take(',')) {
        expect('}');
        break;
      }
    }
    skip_space();
    if (pos_ != text_.size()) fail("unexpected text after the header dict");
    if (!have_descr || !have_order || !have_shape) {
      fail("the header dict needs 'descr', 'fortran_order' and 'shape'");
    }
  }

 private:
  std::string_view text_;
  const std::string& file_;
  std::size_t pos_ = 0;

  [[noreturn]] void fail(const std::string& what) const {
    const std::size_t end = text_.find_last_not_of(" \n");
    throw InputError(file_, "header", what + " in " + std::string(text_.substr(0, end + 1)));
  }
  void skip_space() {
    while (pos_ < text_.size() && (text_[pos_] == ' ' || text_[pos_] == '\n')) ++pos_;
  }
  bool take(char c) {
    skip_space();
    if (pos_ < text_.size() && text_[pos_] == c) {
      ++pos_;
      return true;
    }
    return false;
  }
  void expect(char c) {
    if (!take(c)) fail(std::string("expected '") + c + "' at offset " + std::to_string(pos_));
  }
  std::string quoted() {
    skip_space();
    if (pos_ >= text_.size() || (text_[pos_] != '\'' && text_[pos_] != '"')) {
      fail("expected a quoted string at offset " + std::to_string(pos_));
    }
    const char quote = text_[pos_++];
    const std::size_t end = text_.find(quote, pos_);
    if (end == std::string_view::npos) fail("unterminated string");
    const std::string s(text_.substr(pos_, end - pos_));
    pos_ = end + 1;
    return s;
  }
  std::string_view word() {
    skip_space();
    const std::size_t start = pos_;
    while (pos_ < text_.size() && std::isalpha(static_cast<unsigned char>(text_[pos_]))) ++pos_;
    return text_.substr(start, pos_ - start);
  }
  std::uint64_t integer() {
    skip_space();
    const std::size_t start = pos_;
    std::uint64_t value = 0;
    while (pos_ < text_.size() && text_[pos_] >= '0' && text_[pos_] <= '9') {
      const auto digit = static_cast<std::uint64_t>(text_[pos_++] - '0');
      if (value > (std::numeric_limits<std::uint64_t>::max() - digit) / 10) {
        fail("shape dimension too large");
      }
      value = value * 10 + digit;
    }
    if (pos_ == start) fail("expected a non-negative integer at offset " + std::to_string(pos_));
    return value;
  }
  // "()", "(N,)" or "(A, B, ...)" with an optional trailing comma, as Python writes tuples.
  std::vector<std::uint64_t> tuple() {
    std::vector<std::uint64_t> dims;
    expect('(');
    bool comma = false;
    while (!take(')')) {
      dims.push_back(integer());
      comma = take(',');
      if (!comma) {
        expect(')');
        break;
      }
    }
    if (dims.size() == 1 && !comma) fail("shape (N) is not a tuple; NumPy writes (N,)");
    return dims;
  }
};

}  // namespace

NpyWriter::NpyWriter(const std::filesystem::path& path, NpyType type,
                     std::vector<std::uint64_t> shape)
    : path_(path), type_(type) {
  const auto count = element_count(shape);
  if (!count || *count > std::numeric_limits<std::uint64_t>::max() / item_size(type)) {
    throw Error(path_.string() + ": array shape " + shape_literal(shape) + " is too large");
  }
  expected_ = *count;

  std::string header = std::string("{'descr': '") + descr(type) +
                       "', 'fortran_order': False, 'shape': " + shape_literal(shape) + ", }";
  // NumPy pads with spaces and ends with '\n' so that the data starts 64-byte aligned.
  const std::size_t unpadded = kPreambleSize + header.size() + 1;
  header.append((kAlignment - unpadded % kAlignment) % kAlignment, ' ');
  header += '\n';
  if (header.size() > std::numeric_limits<std::uint16_t>::max()) {
    throw Error(path_.string() + ": array shape has too many dimensions for .npy version 1.0");
  }

  std::string preamble(kMagic, kMagicSize);
  preamble += '\x01';
  preamble += '\x00';
  preamble += static_cast<char>(header.size() & 0xff);
  preamble += static_cast<char>(header.size() >> 8);

  // Owned here until the header is out: a throwing constructor runs no destructor.
  File stream(std::fopen(path_.string().c_str(), "wb"), &std::fclose);
  if (!stream) fail_io(path_, "cannot create");
  const std::string all = preamble + header;
  if (std::fwrite(all.data(), 1, all.size(), stream.get()) != all.size()) {
    fail_io(path_, "cannot write");
  }
  file_ = stream.release();
}

NpyWriter::~NpyWriter() {
  if (file_) std::fclose(file_);
}

void NpyWriter::write(std::span<const float> values) {
  write_typed(NpyType::Float32, values.data(), values.size());
}
void NpyWriter::write(std::span<const std::uint8_t> values) {
  write_typed(NpyType::UInt8, values.data(), values.size());
}
void NpyWriter::write(std::span<const std::uint32_t> values) {
  write_typed(NpyType::UInt32, values.data(), values.size());
}
void NpyWriter::write(std::span<const std::uint64_t> values) {
  write_typed(NpyType::UInt64, values.data(), values.size());
}

void NpyWriter::write_raw(std::span<const std::byte> bytes) {
  if (bytes.size() % item_size(type_) != 0) {
    throw Error(path_.string() + ": " + std::to_string(bytes.size()) +
                " bytes are not whole elements of " + descr(type_));
  }
  write_bytes(bytes.data(), bytes.size(), bytes.size() / item_size(type_));
}

void NpyWriter::write_typed(NpyType type, const void* data, std::uint64_t elements) {
  if (type_ != type) {
    throw Error(path_.string() + ": " + descr(type) + " data for a " + descr(type_) + " array");
  }
  write_bytes(data, elements * item_size(type), elements);
}

void NpyWriter::write_bytes(const void* data, std::size_t bytes, std::uint64_t elements) {
  if (!file_) throw Error(path_.string() + ": write after finish()");
  if (elements > expected_ - written_) {
    throw Error(path_.string() + ": " + std::to_string(written_ + elements) +
                " elements written, more than the shape holds (" + std::to_string(expected_) + ")");
  }
  if (std::fwrite(data, 1, bytes, file_) != bytes) fail_io(path_, "cannot write");
  written_ += elements;
}

void NpyWriter::finish() {
  if (!file_) throw Error(path_.string() + ": finish() called twice");
  if (written_ != expected_) {
    throw Error(path_.string() + ": " + std::to_string(written_) +
                " elements written, the shape holds " + std::to_string(expected_));
  }
  // fclose flushes: a full disk shows up here or as a stream error, not in write().
  const bool stream_error = std::ferror(file_) != 0;
  const int closed = std::fclose(file_);
  file_ = nullptr;
  if (stream_error || closed != 0) fail_io(path_, "cannot write");
}

std::span<const float> NpyArray::floats() const {
  if (type != NpyType::Float32) throw Error("NpyArray::floats() on a uint8 array");
  return {reinterpret_cast<const float*>(data.data()), data.size() / sizeof(float)};
}

std::span<const std::uint8_t> NpyArray::bytes() const {
  if (type != NpyType::UInt8) throw Error("NpyArray::bytes() on a float32 array");
  return {reinterpret_cast<const std::uint8_t*>(data.data()), data.size()};
}

std::span<const std::uint32_t> NpyArray::uint32s() const {
  if (type != NpyType::UInt32) throw Error("NpyArray::uint32s() on an array of another type");
  return {reinterpret_cast<const std::uint32_t*>(data.data()), data.size() / 4};
}

std::span<const std::uint64_t> NpyArray::uint64s() const {
  if (type != NpyType::UInt64) throw Error("NpyArray::uint64s() on an array of another type");
  return {reinterpret_cast<const std::uint64_t*>(data.data()), data.size() / 8};
}

namespace {

// Reads and checks the header of an open .npy stream, leaving it at the first data byte.
NpyHeader read_header(std::FILE* stream, const std::filesystem::path& path) {
  const std::string file = path.string();
  std::error_code ec;
  const std::uintmax_t size = std::filesystem::file_size(path, ec);
  if (ec) throw InputError(file, "file", "cannot get the size: " + ec.message());

  unsigned char preamble[kPreambleSize];
  if (size < kPreambleSize || std::fread(preamble, 1, kPreambleSize, stream) != kPreambleSize) {
    throw InputError(file, "header", "file too short for a .npy header");
  }
  if (std::memcmp(preamble, kMagic, kMagicSize) != 0) {
    throw InputError(file, "header", "not a .npy file (no \\x93NUMPY magic)");
  }
  if (preamble[6] != 1 || preamble[7] != 0) {
    throw InputError(file, "header",
                     "unsupported .npy version " + std::to_string(preamble[6]) + "." +
                         std::to_string(preamble[7]) + " (massreach reads 1.0)");
  }
  const std::size_t header_size = preamble[8] | (std::size_t{preamble[9]} << 8);
  if (size < kPreambleSize + header_size) throw InputError(file, "header", "header truncated");
  std::string header(header_size, '\0');
  if (std::fread(header.data(), 1, header_size, stream) != header_size) {
    throw InputError(file, "header", "header truncated");
  }
  if (header.empty() || header.back() != '\n') {
    throw InputError(file, "header", "header does not end with a newline");
  }

  NpyHeader result;
  HeaderParser(header, file).parse(result.type, result.shape);
  const auto count = element_count(result.shape);
  const std::uintmax_t data_size = size - kPreambleSize - header_size;
  if (!count || *count > data_size / item_size(result.type) ||
      *count * item_size(result.type) != data_size) {
    throw InputError(file, "data",
                     "shape " + shape_literal(result.shape) + " of " + descr(result.type) +
                         " does not match the " + std::to_string(data_size) + " data bytes");
  }
  result.data_bytes = data_size;
  return result;
}

File open_for_reading(const std::filesystem::path& path) {
  File stream(std::fopen(path.string().c_str(), "rb"), &std::fclose);
  if (!stream) {
    throw InputError(path.string(), "file", std::string("cannot open: ") + std::strerror(errno));
  }
  return stream;
}

}  // namespace

NpyHeader read_npy_header(const std::filesystem::path& path) {
  const File stream = open_for_reading(path);
  return read_header(stream.get(), path);
}

NpyArray read_npy(const std::filesystem::path& path) {
  const File stream = open_for_reading(path);
  const NpyHeader header = read_header(stream.get(), path);
  NpyArray array;
  array.type = header.type;
  array.shape = header.shape;
  array.data.resize(static_cast<std::size_t>(header.data_bytes));
  if (std::fread(array.data.data(), 1, array.data.size(), stream.get()) != array.data.size()) {
    throw InputError(path.string(), "data", std::string("cannot read: ") + std::strerror(errno));
  }
  return array;
}

NpyReader::NpyReader(const std::filesystem::path& path) : path_(path) {
  File stream = open_for_reading(path);
  const NpyHeader header = read_header(stream.get(), path);
  type_ = header.type;
  shape_ = header.shape;
  elements_ = header.data_bytes / item_size(type_);
  data_offset_ = static_cast<std::uint64_t>(std::ftell(stream.get()));
  file_ = stream.release();
}

NpyReader::~NpyReader() {
  if (file_) std::fclose(file_);
}

void NpyReader::read(std::uint64_t first, std::uint64_t count, void* out) {
  const std::string file = path_.string();
  if (first > elements_ || count > elements_ - first) {
    throw InputError(file, "data",
                     "elements [" + std::to_string(first) + ", " + std::to_string(first + count) +
                         ") asked for, the array holds " + std::to_string(elements_));
  }
  const std::uint64_t offset = data_offset_ + first * item_size(type_);
  const std::size_t bytes = static_cast<std::size_t>(count * item_size(type_));
  if (offset > static_cast<std::uint64_t>(std::numeric_limits<long>::max()) ||
      std::fseek(file_, static_cast<long>(offset), SEEK_SET) != 0 ||
      std::fread(out, 1, bytes, file_) != bytes) {
    throw InputError(file, "data", std::string("cannot read: ") + std::strerror(errno));
  }
}

void copy_npy_data(const std::filesystem::path& path, NpyWriter& out) {
  const File stream = open_for_reading(path);
  const NpyHeader header = read_header(stream.get(), path);
  std::vector<std::byte> block(std::size_t{8} << 20);
  for (std::uintmax_t left = header.data_bytes; left > 0;) {
    const std::size_t n = static_cast<std::size_t>(std::min<std::uintmax_t>(left, block.size()));
    if (std::fread(block.data(), 1, n, stream.get()) != n) {
      throw InputError(path.string(), "data", std::string("cannot read: ") + std::strerror(errno));
    }
    out.write_raw({block.data(), n});
    left -= n;
  }
}

}  // namespace massreach
