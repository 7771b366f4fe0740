#pragma once
// What each fuzz target feeds: one of massreach's input readers on one file. Bad input must end
// in InputError; a crash, a hang, a sanitizer report or any other exception is a finding. Shared
// by the libFuzzer targets and by tests/test_fuzz_regressions.cpp, which replays the inputs kept
// in fuzz/regressions/.
#include <filesystem>
#include <string>

#include "massreach/error.hpp"
#include "massreach/ik.hpp"
#include "massreach/io.hpp"
#include "massreach/skeleton.hpp"

namespace massreach::fuzz {

enum class Reader { Bvh, Demos, Targets, Limits };

inline const char* reader_name(Reader reader) {
  switch (reader) {
    case Reader::Bvh:
      return "bvh";
    case Reader::Demos:
      return "demos";
    case Reader::Targets:
      return "targets";
    case Reader::Limits:
      return "limits";
  }
  return "?";
}

// True when the file was accepted, false when it was rejected with InputError.
inline bool read_with(Reader reader, const std::filesystem::path& file) {
  try {
    switch (reader) {
      case Reader::Bvh:
        read_bvh(file);
        break;
      case Reader::Demos:
        read_demos(file);
        break;
      case Reader::Targets:
        read_targets(file);
        break;
      case Reader::Limits: {
        // The built-in human's right arm, the chain a limits file most often names.
        static const Skeleton human = default_human();
        ChainModel chain = make_chain(human, "(built-in human)", "RightArm", "RightHand_end");
        apply_limits(chain, file);
        break;
      }
    }
    return true;
  } catch (const InputError&) {
    return false;
  }
}

}  // namespace massreach::fuzz
