# libFuzzer targets (clang only). Configure a separate build, e.g.
#   CXX=clang++ cmake -B build/fuzz -G Ninja -DSPHERE_BUILD_FUZZERS=ON -DSPHERE_BUILD_CALIBRATION=OFF
#   cmake --build build/fuzz --target <fuzzer> && build/fuzz/tests/fuzz/<fuzzer> -max_total_time=60
# Each fuzzer compiles the sources it exercises itself, so they are instrumented for coverage
# without rebuilding the whole project with -fsanitize=fuzzer-no-link.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "SPHERE_BUILD_FUZZERS needs clang (libFuzzer); got ${CMAKE_CXX_COMPILER_ID}")
endif()

function(sphere_add_fuzzer name)
  cmake_parse_arguments(F "" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${F_SOURCES})
  sphere_target_defaults(${name})
  target_include_directories(${name} PRIVATE
    ${PROJECT_SOURCE_DIR}/include ${PROJECT_BINARY_DIR}/include)
  target_compile_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined -g)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_libraries(${name} PRIVATE ${F_LIBS})
endfunction()

# trajectory and ground-truth CSV I/O, and the metrics on whatever parses
sphere_add_fuzzer(csv_fuzzer SOURCES csv_fuzzer.cpp
  ${PROJECT_SOURCE_DIR}/src/trajectory_io.cpp
  ${PROJECT_SOURCE_DIR}/src/metrics.cpp
  ${PROJECT_SOURCE_DIR}/src/types.cpp)
# libFuzzer writes new inputs into the first corpus folder: a build-tree one, so the checked-in
# seeds stay as they are.
file(MAKE_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/corpus/csv)
add_test(NAME fuzz/csv_smoke
  COMMAND csv_fuzzer -seed=1 -runs=20000 -max_len=2048 -dict=${CMAKE_CURRENT_SOURCE_DIR}/csv.dict
          ${CMAKE_CURRENT_BINARY_DIR}/corpus/csv ${CMAKE_CURRENT_SOURCE_DIR}/corpus/csv)
set_tests_properties(fuzz/csv_smoke PROPERTIES LABELS unit TIMEOUT 120)

# The config loader and the detector need most of sphere_core (Options::Validate of every
# component, the detectors' helpers), so they link it. The fuzz preset compiles the whole build
# with -fsanitize=fuzzer-no-link, so sphere_core is instrumented for coverage too.
sphere_add_fuzzer(config_fuzzer SOURCES config_fuzzer.cpp LIBS sphere_core)
sphere_add_fuzzer(detector_fuzzer SOURCES detector_fuzzer.cpp LIBS sphere_core)
file(MAKE_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/corpus/config ${CMAKE_CURRENT_BINARY_DIR}/corpus/detector)
# Short runs, bounded in time so CI's fuzz stage stays under 2 minutes with the CSV one;
# tests/fuzz/README.md gives the longer runs.
add_test(NAME fuzz/config_smoke
  COMMAND config_fuzzer -seed=1 -runs=4000 -max_total_time=60 -timeout=10 -max_len=4096 -dict=${CMAKE_CURRENT_SOURCE_DIR}/config.dict
          ${CMAKE_CURRENT_BINARY_DIR}/corpus/config ${CMAKE_CURRENT_SOURCE_DIR}/corpus/config)
add_test(NAME fuzz/detector_smoke
  COMMAND detector_fuzzer -seed=1 -runs=400 -max_total_time=60 -max_len=24576 -timeout=10
          ${CMAKE_CURRENT_BINARY_DIR}/corpus/detector ${CMAKE_CURRENT_SOURCE_DIR}/corpus/detector)
set_tests_properties(fuzz/config_smoke fuzz/detector_smoke PROPERTIES LABELS unit TIMEOUT 120)
