cmake_minimum_required(VERSION 3.20)
project(massreach VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(MASSREACH_WERROR "Treat compiler warnings as errors" OFF)
option(MASSREACH_TESTS "Build the Catch2 tests" ON)
option(MASSREACH_BENCH "Build the benchmarks" ON)
option(MASSREACH_SANITIZE "Build with address and undefined-behaviour sanitizers" OFF)
option(MASSREACH_FUZZ "Build the libFuzzer targets of fuzz/ (clang; target fuzzers)" OFF)

find_package(Threads REQUIRED)
find_package(Vulkan REQUIRED)
find_package(glm REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(CLI11 REQUIRED)
find_program(GLSLANG_VALIDATOR glslangValidator REQUIRED)

set(massreach_warnings -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion)
if(MASSREACH_WERROR)
  list(APPEND massreach_warnings -Werror)
endif()
if(MASSREACH_SANITIZE)
  # GCC 12 with -fsanitize=address reports -Wmaybe-uninitialized inside libstdc++'s <regex> (pulled
  # in by Catch2): a known false positive of that combination, so it is kept as a warning there.
  # -O1 (after the build type's -O3, so it wins): the sanitized build compiles about twice as fast
  # as at -O3, which keeps CI's sanitizer step in its time, and ASan's reports stay exact.
  add_compile_options(-O1 -fsanitize=address,undefined -fno-omit-frame-pointer
                      -Wno-error=maybe-uninitialized)
  add_link_options(-fsanitize=address,undefined)
endif()

# Shaders compile at build time and are embedded as uint32_t arrays: nothing is loaded from a path
# at run time. Each shaders/NAME.comp becomes ${build}/shaders/NAME.spv.h with array NAME_spv.
file(GLOB shader_sources CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/shaders/*.comp)
file(GLOB shader_includes CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/shaders/*.glsl
     ${CMAKE_SOURCE_DIR}/shaders/*.h)
set(shader_headers)
# glslangValidator does not create the output folder (and exits 0 when it cannot write there).
file(MAKE_DIRECTORY ${CMAKE_BINARY_DIR}/shaders)
foreach(shader ${shader_sources})
  get_filename_component(name ${shader} NAME_WE)
  set(header ${CMAKE_BINARY_DIR}/shaders/${name}.spv.h)
  add_custom_command(
    OUTPUT ${header}
    COMMAND ${GLSLANG_VALIDATOR} -V --target-env vulkan1.1 -I${CMAKE_SOURCE_DIR}/shaders
            --vn ${name}_spv -o ${header} ${shader}
    DEPENDS ${shader} ${shader_includes}
    COMMENT "Compiling shader ${name}.comp"
    VERBATIM)
  list(APPEND shader_headers ${header})
endforeach()
add_custom_target(massreach_shaders DEPENDS ${shader_headers})

file(GLOB core_sources CONFIGURE_DEPENDS host/*.cpp host/cpu/*.cpp host/io/*.cpp host/reference/*.cpp
     host/vk/*.cpp)
add_library(massreach_core STATIC ${core_sources})
add_dependencies(massreach_core massreach_shaders)
target_include_directories(massreach_core
  PUBLIC ${CMAKE_SOURCE_DIR}/include
  PRIVATE ${CMAKE_SOURCE_DIR}/host ${CMAKE_SOURCE_DIR}/shaders ${CMAKE_BINARY_DIR}/shaders)
target_compile_definitions(massreach_core PUBLIC GLM_FORCE_XYZW_ONLY
  PRIVATE VULKAN_HPP_NO_CONSTRUCTORS)
# The Vulkan loader is opened at run time (vk::raii::Context), not linked: without it massreach
# still starts, says so, and runs the CPU backend.
target_link_libraries(massreach_core PUBLIC glm::glm Threads::Threads
  PRIVATE Vulkan::Headers nlohmann_json::nlohmann_json ${CMAKE_DL_LIBS})
target_compile_options(massreach_core PRIVATE ${massreach_warnings})

file(GLOB cli_sources CONFIGURE_DEPENDS host/cli/*.cpp)
add_executable(massreach ${cli_sources})
target_link_libraries(massreach PRIVATE massreach_core CLI11::CLI11 nlohmann_json::nlohmann_json)
target_include_directories(massreach PRIVATE ${CMAKE_SOURCE_DIR}/host)
# Where `massreach experiment` finds its plotting script (Python only for plots).
target_compile_definitions(massreach PRIVATE MASSREACH_SCRIPTS_DIR="${CMAKE_SOURCE_DIR}/scripts")
target_compile_options(massreach PRIVATE ${massreach_warnings})

if(MASSREACH_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(MASSREACH_BENCH)
  add_subdirectory(bench)
endif()
if(MASSREACH_FUZZ)
  add_subdirectory(fuzz)
endif()
