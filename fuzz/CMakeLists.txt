# libFuzzer targets for the input readers (MASSREACH_FUZZ=ON, with clang, in its own build dir:
# scripts/fuzz.sh configures, builds and runs them). Only the sources the readers need are built
# here, without the Vulkan backend, with the fuzzer's coverage and the address and
# undefined-behaviour sanitizers.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "MASSREACH_FUZZ needs clang (libFuzzer): -DCMAKE_CXX_COMPILER=clang++")
endif()
file(GLOB fuzz_core_sources CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/host/*.cpp
     ${CMAKE_SOURCE_DIR}/host/cpu/*.cpp ${CMAKE_SOURCE_DIR}/host/io/*.cpp)
# -O1: the build is part of every CI run, and coverage-guided fuzzing gains little from -O2.
set(fuzz_flags -O1 -fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
add_library(massreach_fuzz_core STATIC ${fuzz_core_sources})
target_include_directories(massreach_fuzz_core PUBLIC ${CMAKE_SOURCE_DIR}/include
  PRIVATE ${CMAKE_SOURCE_DIR}/host ${CMAKE_SOURCE_DIR}/shaders)
target_compile_definitions(massreach_fuzz_core PUBLIC GLM_FORCE_XYZW_ONLY)
target_compile_options(massreach_fuzz_core PRIVATE ${fuzz_flags} -fsanitize=fuzzer-no-link)
target_link_libraries(massreach_fuzz_core PUBLIC glm::glm Threads::Threads
  PRIVATE nlohmann_json::nlohmann_json)

add_custom_target(fuzzers)
foreach(reader bvh demos targets limits)
  string(SUBSTRING ${reader} 0 1 first)
  string(TOUPPER ${first} first)
  string(SUBSTRING ${reader} 1 -1 rest)
  add_executable(fuzz_${reader} fuzz_reader.cpp)
  target_compile_definitions(fuzz_${reader} PRIVATE MASSREACH_FUZZ_READER=${first}${rest})
  target_compile_options(fuzz_${reader} PRIVATE ${fuzz_flags} -fsanitize=fuzzer)
  target_link_options(fuzz_${reader} PRIVATE ${fuzz_flags} -fsanitize=fuzzer)
  target_link_libraries(fuzz_${reader} PRIVATE massreach_fuzz_core)
  add_dependencies(fuzzers fuzz_${reader})
endforeach()
