find_package(Catch2 2 REQUIRED)
include(Catch)

file(GLOB test_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(massreach_tests ${test_sources})
target_link_libraries(massreach_tests PRIVATE massreach_core Catch2::Catch2 nlohmann_json::nlohmann_json
                      Vulkan::Headers)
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
catch_discover_tests(massreach_tests PROPERTIES ENVIRONMENT "MASSREACH_VALIDATION=1")
