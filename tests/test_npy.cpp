// NumPy .npy files (DESIGN.md s.4): streamed writes read back exactly, and NumPy itself opens
// them with numpy.load(path, mmap_mode="r").
#include <algorithm>
#include <filesystem>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include "massreach/error.hpp"
#include "massreach/io.hpp"
#include "support.hpp"

using namespace massreach;
using namespace massreach::test;
using Catch::Matchers::Contains;

namespace {

namespace fs = std::filesystem;

bool have_numpy() {
  return run_shell("/usr/bin/python3 -c 'import numpy'").status == 0;
}

// Runs `python` (which sees the file as sys.argv[1]) and returns what it printed.
std::string run_python(const std::string& python, const fs::path& path) {
  const ShellResult r =
      run_shell("/usr/bin/python3 -c " + shell_quote(python) + " " + shell_quote(path.string()));
  CHECK(r.status == 0);
  return r.output;
}

// NumPy opens the file memory-mapped and sees `dtype_and_shape` ("float32 (1000, 3)") and `sum`.
void check_numpy_sees(const fs::path& path, const std::string& dtype_and_shape, double sum) {
  if (!have_numpy()) {
    WARN("/usr/bin/python3 with numpy not found: NumPy interoperability not checked");
    return;
  }
  const std::string summary = run_python(
      "import sys, numpy; a = numpy.load(sys.argv[1], mmap_mode='r'); "
      "print(a.dtype, a.shape, float(a.sum()))",
      path);
  const std::string prefix = dtype_and_shape + " ";
  REQUIRE(summary.starts_with(prefix));
  CHECK(std::stod(summary.substr(prefix.size())) == sum);
}

// A valid header for `dict`, padded as NumPy pads it.
std::string npy_with_header(std::string dict, const std::string& data) {
  dict.append((64 - (10 + dict.size() + 1) % 64) % 64, ' ');
  dict += '\n';
  std::string out("\x93NUMPY\x01\x00", 8);
  out += static_cast<char>(dict.size() & 0xff);
  out += static_cast<char>(dict.size() >> 8);
  return out + dict + data;
}

}  // namespace

TEST_CASE("float32 arrays written in chunks read back exactly", "[cpu][io]") {
  TempDir dir;
  const fs::path path = dir / "hand.npy";
  constexpr std::size_t kRows = 1000;
  // Quarter steps keep every partial sum exact in float32, so NumPy's sum is exact too.
  std::vector<float> values(kRows * 3);
  double sum = 0.0;
  for (std::size_t i = 0; i < values.size(); ++i) {
    values[i] = static_cast<float>(i % 13) * 0.25f - 1.0f;
    sum += values[i];
  }
  {
    NpyWriter writer(path, NpyType::Float32, {kRows, 3});
    const std::span<const float> all(values);
    writer.write(all.subspan(0, 1));
    writer.write(all.subspan(1, 0));
    writer.write(all.subspan(1, 1500));
    writer.write(all.subspan(1501));
    writer.finish();
  }

  const std::string bytes = read_text(path);
  REQUIRE(bytes.size() > 10);
  CHECK(bytes.substr(0, 8) == std::string("\x93NUMPY\x01\x00", 8));
  const std::size_t header_size = static_cast<unsigned char>(bytes[8]) |
                                  static_cast<std::size_t>(static_cast<unsigned char>(bytes[9]))
                                      << 8;
  CHECK((10 + header_size) % 64 == 0);
  CHECK(bytes[10 + header_size - 1] == '\n');
  CHECK(bytes.substr(10).starts_with(
      "{'descr': '<f4', 'fortran_order': False, 'shape': (1000, 3), }"));
  CHECK(bytes.size() == 10 + header_size + values.size() * sizeof(float));

  const NpyArray array = read_npy(path);
  CHECK(array.type == NpyType::Float32);
  CHECK(array.shape == std::vector<std::uint64_t>{kRows, 3});
  const auto floats = array.floats();
  REQUIRE(floats.size() == values.size());
  CHECK(std::equal(floats.begin(), floats.end(), values.begin()));

  check_numpy_sees(path, "float32 (1000, 3)", sum);
}

TEST_CASE("uint8 1-D arrays round-trip and open in NumPy", "[cpu][io]") {
  TempDir dir;
  const fs::path path = dir / "ik_status.npy";
  std::vector<std::uint8_t> values(777);
  unsigned sum = 0;
  for (std::size_t i = 0; i < values.size(); ++i) {
    values[i] = static_cast<std::uint8_t>(i * 7 % 256);
    sum += values[i];
  }
  NpyWriter writer(path, NpyType::UInt8, {values.size()});
  const std::span<const std::uint8_t> all(values);
  writer.write(all.first(100));
  writer.write(all.subspan(100));
  writer.finish();

  const std::string bytes = read_text(path);
  CHECK(
      bytes.substr(10).starts_with("{'descr': '|u1', 'fortran_order': False, 'shape': (777,), }"));
  const NpyArray array = read_npy(path);
  CHECK(array.type == NpyType::UInt8);
  CHECK(array.shape == std::vector<std::uint64_t>{777});
  CHECK(std::equal(array.bytes().begin(), array.bytes().end(), values.begin(), values.end()));

  check_numpy_sees(path, "uint8 (777,)", sum);
}

TEST_CASE("empty arrays are valid", "[cpu][io]") {
  TempDir dir;
  const fs::path path = dir / "joints.npy";
  NpyWriter writer(path, NpyType::Float32, {0, 7});
  writer.finish();
  const NpyArray array = read_npy(path);
  CHECK(array.shape == std::vector<std::uint64_t>{0, 7});
  CHECK(array.floats().empty());
}

TEST_CASE("read_npy reads what NumPy writes", "[cpu][io]") {
  if (!have_numpy()) {
    WARN("/usr/bin/python3 with numpy not found: NumPy interoperability not checked");
    return;
  }
  TempDir dir;
  const fs::path path = dir / "numpy.npy";
  CHECK(run_python("import sys, numpy; numpy.save(sys.argv[1], "
                   "numpy.arange(6, dtype='<f4').reshape(2, 3) / 4)",
                   path)
            .empty());
  const NpyArray array = read_npy(path);
  CHECK(array.shape == std::vector<std::uint64_t>{2, 3});
  const std::vector<float> expected{0.0f, 0.25f, 0.5f, 0.75f, 1.0f, 1.25f};
  CHECK(std::equal(array.floats().begin(), array.floats().end(), expected.begin(), expected.end()));
}

TEST_CASE("NpyWriter refuses a wrong element count", "[cpu][io]") {
  TempDir dir;
  const fs::path path = dir / "short.npy";
  const std::vector<float> values(5, 1.0f);
  SECTION("too few") {
    NpyWriter writer(path, NpyType::Float32, {2, 3});
    writer.write(values);
    CHECK_THROWS_AS(writer.finish(), Error);
    CHECK_THROWS_WITH(writer.finish(), Contains(path.string()) && Contains("5 elements written"));
  }
  SECTION("too many") {
    NpyWriter writer(path, NpyType::Float32, {2, 2});
    CHECK_THROWS_WITH(writer.write(values), Contains(path.string()) && Contains("more than"));
  }
  SECTION("wrong element type") {
    NpyWriter writer(path, NpyType::UInt8, {5});
    CHECK_THROWS_AS(writer.write(values), Error);
  }
}

TEST_CASE("NpyWriter refuses shapes whose size overflows", "[cpu][io]") {
  TempDir dir;
  const fs::path path = dir / "huge.npy";
  const std::uint64_t big = std::uint64_t{1} << 32;
  CHECK_THROWS_WITH(NpyWriter(path, NpyType::Float32, {big, big}),
                    Contains(path.string()) && Contains("too large"));
  CHECK_THROWS_WITH(NpyWriter(path, NpyType::Float32, {big, big / 4}), Contains("too large"));
  CHECK_FALSE(fs::exists(path));
}

TEST_CASE("NpyWriter names the path it cannot create", "[cpu][io]") {
  TempDir dir;
  const fs::path path = dir / "no-such-dir" / "hand.npy";
  CHECK_THROWS_WITH(NpyWriter(path, NpyType::Float32, {1}),
                    Contains(path.string()) && Contains("cannot create"));
}

TEST_CASE("read_npy refuses malformed files, naming the file and the problem", "[cpu][io]") {
  TempDir dir;
  const fs::path path = dir / "bad.npy";
  const std::string four_floats(16, '\0');
  auto check = [&](const std::string& bytes, const std::string& what) {
    write_text(path, bytes);
    CHECK_THROWS_WITH(read_npy(path), Contains(path.string()) && Contains(what));
  };
  check("", "too short");
  check(std::string("\x93NUMPX\x01\x00\x10\x00", 10) + std::string(16, ' '), "magic");
  std::string v2 =
      npy_with_header("{'descr': '<f4', 'fortran_order': False, 'shape': (4,), }", four_floats);
  v2[6] = 2;
  check(v2, "version 2.0");
  check(npy_with_header("{'descr': '<f8', 'fortran_order': False, 'shape': (2,), }", four_floats),
        "unsupported descr '<f8'");
  check(npy_with_header("{'descr': '<f4', 'fortran_order': True, 'shape': (2, 2), }", four_floats),
        "only C order");
  check(npy_with_header("{'descr': '<f4', 'fortran_order': False, 'shape': (4), }", four_floats),
        "not a tuple");
  check(npy_with_header("{'descr': '<f4', 'fortran_order': False, }", four_floats),
        "needs 'descr', 'fortran_order' and 'shape'");
  check(npy_with_header("{'descr': '<f4', 'descr': '<f4', 'fortran_order': False, 'shape': (4,)}",
                        four_floats),
        "repeated key 'descr'");
  check(npy_with_header("{'descr': '<f4', 'fortran_order': False, 'shape': (5,), }", four_floats),
        "does not match the 16 data bytes");
  check(npy_with_header("{'descr': '<f4', 'fortran_order': False, 'shape': (3,), }", four_floats),
        "does not match the 16 data bytes");
  check(npy_with_header(
            "{'descr': '<f4', 'fortran_order': False, 'shape': (4294967296, 4294967296), }",
            four_floats),
        "does not match");
  std::string unterminated =
      npy_with_header("{'descr': '<f4', 'fortran_order': False, 'shape': (4,), }", four_floats);
  unterminated[unterminated.size() - four_floats.size() - 1] = ' ';
  check(unterminated, "does not end with a newline");
  // Key order, quote style and a trailing comma are Python syntax that NumPy accepts: so do we.
  write_text(path,
             npy_with_header("{\"shape\": (2,2,), \"fortran_order\": False, \"descr\": \"<f4\"}",
                             four_floats));
  CHECK(read_npy(path).shape == std::vector<std::uint64_t>{2, 2});
}
