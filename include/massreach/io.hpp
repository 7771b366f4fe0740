#pragma once
// Reading jobs and writing results: massreach JSON inputs, NumPy .npy arrays.
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "massreach/job.hpp"

namespace massreach {

// Read and validate `massreach.demos/1` and `massreach.targets/1` files. Any problem throws
// InputError naming the file and the field path ("demos[2].time[5]") and what is wrong.
DemoSet read_demos(const std::filesystem::path& path);
TargetSet read_targets(const std::filesystem::path& path);

// Writes `massreach.demos/1` that read_demos reads back to the same values (hand_orientation and
// source where a demo has them). Written as PATH.partial and renamed: whole or absent.
void write_demos(const std::filesystem::path& path, const DemoSet& demos);

// Writes `text` as the whole file; throws Error naming the file when it cannot.
void write_whole_file(const std::filesystem::path& path, std::string_view text);

// float32 '<f4', uint8 '|u1', uint32 '<u4', uint64 '<u8'.
enum class NpyType { Float32, UInt8, UInt32, UInt64 };

// Streams a C-order array of a known shape into a NumPy .npy file, chunk by chunk, so a result of
// any size is written with bounded memory. finish() checks every element arrived.
class NpyWriter {
 public:
  NpyWriter(const std::filesystem::path& path, NpyType type, std::vector<std::uint64_t> shape);
  ~NpyWriter();
  NpyWriter(const NpyWriter&) = delete;
  NpyWriter& operator=(const NpyWriter&) = delete;

  void write(std::span<const float> values);
  void write(std::span<const std::uint8_t> values);
  void write(std::span<const std::uint32_t> values);
  void write(std::span<const std::uint64_t> values);
  // Whole elements of the array's own type, as bytes (copying from another .npy).
  void write_raw(std::span<const std::byte> bytes);
  void finish();

 private:
  void write_typed(NpyType type, const void* data, std::uint64_t elements);
  void write_bytes(const void* data, std::size_t bytes, std::uint64_t elements);
  std::filesystem::path path_;
  NpyType type_;
  std::uint64_t expected_ = 0;
  std::uint64_t written_ = 0;
  std::FILE* file_ = nullptr;
};

// A whole .npy file in memory (tests and verify).
struct NpyArray {
  NpyType type = NpyType::Float32;
  std::vector<std::uint64_t> shape;
  std::vector<std::byte> data;
  std::span<const float> floats() const;
  std::span<const std::uint8_t> bytes() const;
  std::span<const std::uint32_t> uint32s() const;
  std::span<const std::uint64_t> uint64s() const;
};
NpyArray read_npy(const std::filesystem::path& path);

// A .npy file's header, checked against its size; throws InputError naming the file.
struct NpyHeader {
  NpyType type = NpyType::Float32;
  std::vector<std::uint64_t> shape;
  std::uintmax_t data_bytes = 0;
};
NpyHeader read_npy_header(const std::filesystem::path& path);
// Appends the data of the .npy at `path` to `out` in blocks (bounded memory, any size).
void copy_npy_data(const std::filesystem::path& path, NpyWriter& out);

// Reads parts of a .npy file without loading it whole: a sample of a result of any size. A bad
// header, a size that does not match the shape, or a read outside the array throws InputError
// naming the file.
class NpyReader {
 public:
  explicit NpyReader(const std::filesystem::path& path);
  ~NpyReader();
  NpyReader(const NpyReader&) = delete;
  NpyReader& operator=(const NpyReader&) = delete;

  NpyType type() const { return type_; }
  const std::vector<std::uint64_t>& shape() const { return shape_; }
  std::uint64_t elements() const { return elements_; }
  // `count` elements from element `first` on, into `out` (room for count elements of type()).
  void read(std::uint64_t first, std::uint64_t count, void* out);

 private:
  std::filesystem::path path_;
  NpyType type_ = NpyType::Float32;
  std::vector<std::uint64_t> shape_;
  std::uint64_t elements_ = 0;
  std::uint64_t data_offset_ = 0;
  std::FILE* file_ = nullptr;
};

}  // namespace massreach
