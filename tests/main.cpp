// Catch2's session, then the validation verdict: ctest runs each case in its own process with
// MASSREACH_VALIDATION=1, so a Vulkan validation message that no test provoked on purpose fails
// the case it came from.
#define CATCH_CONFIG_RUNNER
#include <cstdio>

#include <catch2/catch.hpp>

#include "massreach/vulkan.hpp"
#include "support.hpp"

int main(int argc, char** argv) {
  const int failed = Catch::Session().run(argc, argv);
  const std::uint64_t unexpected =
      massreach::vulkan_validation_messages() - massreach::test::g_expected_validation_messages;
  if (unexpected > 0) {
    std::fprintf(stderr, "FAILED: %llu Vulkan validation message(s) (printed above)\n",
                 static_cast<unsigned long long>(unexpected));
    return failed > 0 ? failed : 1;
  }
  return failed;
}
