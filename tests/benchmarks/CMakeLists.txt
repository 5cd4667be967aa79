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
sphere_add_benchmark(synthetic_bench SOURCES synthetic_bench.cpp LIBS sphere_synthetic)

# detectors
sphere_add_benchmark(detector_bench SOURCES detector_bench.cpp LIBS sphere_core sphere_synthetic)
sphere_add_benchmark(window_search_bench SOURCES window_search_bench.cpp LIBS sphere_core)

# trackers and filter
sphere_add_benchmark(tracker_bench SOURCES tracker_bench.cpp LIBS sphere_core opencv_tracking)

# engine
sphere_add_benchmark(engine_bench SOURCES engine_bench.cpp LIBS sphere_core sphere_synthetic)
# A plain main (not Google Benchmark): it times whole runs of the app against decoding alone.
add_executable(tracker_app_bench tracker_app_bench.cpp)
sphere_target_defaults(tracker_app_bench)
target_link_libraries(tracker_app_bench PRIVATE sphere_tools sphere_synthetic)
# The long clip it renders on its first run is kept here (build tree, not the sources).
target_compile_definitions(tracker_app_bench PRIVATE SPHERE_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
                                                     SPHERE_BENCH_CLIP_DIR="${CMAKE_CURRENT_BINARY_DIR}/clips")

# queue and streaming
sphere_add_benchmark(queue_bench SOURCES queue_bench.cpp LIBS sphere_core)

# calibration
if(SPHERE_BUILD_CALIBRATION)
  sphere_add_benchmark(calibration_bench SOURCES calibration_bench.cpp
                       LIBS sphere_calib sphere_synthetic)
endif()
