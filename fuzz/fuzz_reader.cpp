// One libFuzzer target per reader: MASSREACH_FUZZ_READER (set per target in fuzz/CMakeLists.txt)
// picks which. Each input is written to a scratch file of this process and read back, since the
// readers take paths, as the CLI gives them.
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <fstream>

#include "read_input.hpp"

namespace {

const std::filesystem::path& scratch_file() {
  static const std::filesystem::path path =
      std::filesystem::temp_directory_path() /
      ("massreach-fuzz-" + std::to_string(::getpid()) + "." +
       massreach::fuzz::reader_name(massreach::fuzz::Reader::MASSREACH_FUZZ_READER));
  return path;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  {
    std::ofstream out(scratch_file(), std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
    if (!out) std::abort();
  }
  massreach::fuzz::read_with(massreach::fuzz::Reader::MASSREACH_FUZZ_READER, scratch_file());
  return 0;
}
