find_package(Catch2 2 REQUIRED)
# The assimp library reads the BVH takes independently of massreach's reader (test_take.cpp).
find_package(assimp REQUIRED)
include(Catch)

file(GLOB test_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(massreach_tests ${test_sources})
target_link_libraries(massreach_tests PRIVATE massreach_core Catch2::Catch2 nlohmann_json::nlohmann_json
                      Vulkan::Headers assimp::assimp)
target_include_directories(massreach_tests PRIVATE ${CMAKE_SOURCE_DIR}/host ${CMAKE_SOURCE_DIR}/shaders
                           ${CMAKE_BINARY_DIR}/shaders)
target_compile_options(massreach_tests PRIVATE ${massreach_warnings})
# Where the tests find the CLI they drive and the data they read in place (never copied).
target_compile_definitions(massreach_tests PRIVATE
  MASSREACH_CLI="$<TARGET_FILE:massreach>"
  MASSREACH_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
  MASSREACH_SHARED_DIR="${CMAKE_SOURCE_DIR}/../shared"
  MASSREACH_BVH_DIR="/usr/share/assimp/models/BVH")
if(MASSREACH_SANITIZE)
  target_compile_definitions(massreach_tests PRIVATE MASSREACH_SANITIZED)
endif()
add_dependencies(massreach_tests massreach)
# Every GPU test runs with the validation layer, except in the sanitizer build: the layer leaks a
# few KB of its own (synchronization validation) and the loader unloads it before LeakSanitizer
# looks, so the leaks come from an unnamed module no suppression can match. The plain build's run
# covers validation.
if(MASSREACH_SANITIZE)
  set(validation 0)
else()
  set(validation 1)
endif()
catch_discover_tests(massreach_tests PROPERTIES ENVIRONMENT "MASSREACH_VALIDATION=${validation}")
# The Slurm example on a one-node cluster started on localhost (root, slurm-wlm and munge needed;
# exit 77 = skipped otherwise).
add_test(NAME slurm_local_cluster
         COMMAND bash ${CMAKE_SOURCE_DIR}/examples/slurm/test-local-cluster.sh $<TARGET_FILE:massreach>)
set_tests_properties(slurm_local_cluster PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 300)
