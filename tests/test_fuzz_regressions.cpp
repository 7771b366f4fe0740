// Every input the fuzzers found a problem with, kept under fuzz/regressions/READER/ once fixed,
// replayed through the same reader: it must be accepted or rejected with InputError, in every
// build (the sanitizer build of scripts/test.sh included). Also the seeds of fuzz/seeds/, which
// are valid files and must be accepted.
#include <catch2/catch.hpp>

#include "../fuzz/read_input.hpp"

namespace fs = std::filesystem;
using massreach::fuzz::Reader;

TEST_CASE("fuzzer findings stay fixed: accepted or InputError, nothing else", "[cpu][fuzz]") {
  const fs::path fuzz_dir = fs::path(MASSREACH_SOURCE_DIR) / "fuzz";
  int replayed = 0;
  for (const Reader reader : {Reader::Bvh, Reader::Demos, Reader::Targets, Reader::Limits}) {
    const fs::path dir = fuzz_dir / "regressions" / massreach::fuzz::reader_name(reader);
    if (!fs::exists(dir)) continue;
    for (const fs::directory_entry& input : fs::directory_iterator(dir)) {
      INFO(input.path());
      CHECK_NOTHROW(massreach::fuzz::read_with(reader, input.path()));
      ++replayed;
    }
  }
  WARN(replayed << " fuzzer finding(s) replayed");
  for (const Reader reader : {Reader::Demos, Reader::Targets, Reader::Limits}) {
    for (const fs::directory_entry& seed :
         fs::directory_iterator(fuzz_dir / "seeds" / massreach::fuzz::reader_name(reader))) {
      INFO(seed.path());
      CHECK(massreach::fuzz::read_with(reader, seed.path()));
    }
  }
}
