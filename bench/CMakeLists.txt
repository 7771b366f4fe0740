# Orocos KDL, the peer bench_peers compares with, is optional: without it bench_peers is skipped.
find_package(PkgConfig QUIET)
if(PkgConfig_FOUND)
  pkg_check_modules(OROCOS_KDL QUIET IMPORTED_TARGET orocos-kdl)
endif()

file(GLOB bench_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
foreach(source ${bench_sources})
  get_filename_component(name ${source} NAME_WE)
  if(name STREQUAL "bench_peers" AND NOT OROCOS_KDL_FOUND)
    message(STATUS "Orocos KDL (pkg-config orocos-kdl) not found: bench_peers is not built")
    continue()
  endif()
  add_executable(${name} ${source})
  target_link_libraries(${name} PRIVATE massreach_core nlohmann_json::nlohmann_json)
  target_include_directories(${name} PRIVATE ${CMAKE_SOURCE_DIR}/host)
  target_compile_options(${name} PRIVATE ${massreach_warnings})
endforeach()
if(TARGET bench_peers)
  target_link_libraries(bench_peers PRIVATE PkgConfig::OROCOS_KDL)
endif()
# The benchmarks' options, bench_peers' JSON and the README's report scripts on tiny batches
# (exit 77 = skipped without bench_peers).
if(MASSREACH_TESTS)
  add_test(NAME benchmarks_and_report_scripts
           COMMAND bash ${CMAKE_SOURCE_DIR}/tests/benchmarks.sh ${CMAKE_CURRENT_BINARY_DIR})
  set_tests_properties(benchmarks_and_report_scripts PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 300)
endif()
