# Google Benchmark binaries. Speed is measured here, never in timed tests.
# Each prints its budget from ../shared/docs/design.md beside the measurement.
find_package(benchmark REQUIRED)

function(sphere_add_benchmark name)
  cmake_parse_arguments(B "" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${B_SOURCES})
  sphere_target_defaults(${name})
  target_link_libraries(${name} PRIVATE ${B_LIBS} benchmark::benchmark benchmark::benchmark_main)
endfunction()

# synthetic renderer

# detectors

# trackers and filter

# engine

# queue and streaming
sphere_add_benchmark(queue_bench SOURCES queue_bench.cpp LIBS sphere_core)

# calibration
