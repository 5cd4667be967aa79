# One GoogleTest binary per component, registered as `component/Suite.Test`, so that
# `ctest -R kalman` selects one component. Labels:
#   unit        fast tests, part of the default run
#   regression  longer accuracy runs on synthetic presets (still in the default run when fast)
#   long        soak and long regression runs, excluded by the presets' default filter
# Tests on ../shared/data/real skip when the folder is absent; they keep their binary's label
# and are selected by name: `ctest -R "TheReal|Av1"`.
find_package(GTest REQUIRED)
include(GoogleTest)

set(SPHERE_REAL_DATA_DIR "${PROJECT_SOURCE_DIR}/../shared/data/real" CACHE PATH
    "Real footage for optional checks; tests skip when it is absent")

# One label per test binary: CMake 3.25's PRE_TEST discovery does not keep a list of labels.
function(sphere_add_test component)
  cmake_parse_arguments(T "" "TIMEOUT" "SOURCES;LIBS;LABELS" ${ARGN})
  if(NOT T_LABELS)
    set(T_LABELS unit)
  endif()
  if(NOT T_TIMEOUT)
    set(T_TIMEOUT 300)
  endif()
  set(target ${component}_test)
  add_executable(${target} ${T_SOURCES})
  sphere_target_defaults(${target})
  target_link_libraries(${target} PRIVATE ${T_LIBS} GTest::gtest GTest::gmock GTest::gtest_main)
  target_compile_definitions(${target} PRIVATE
    SPHERE_REAL_DATA_DIR="${SPHERE_REAL_DATA_DIR}"
    SPHERE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  gtest_discover_tests(${target}
    TEST_PREFIX "${component}/"
    DISCOVERY_MODE PRE_TEST
    PROPERTIES LABELS "${T_LABELS}" TIMEOUT ${T_TIMEOUT})
endfunction()

# core types
sphere_add_test(types SOURCES types_test.cpp LIBS sphere_core)
sphere_add_test(assignment SOURCES assignment_test.cpp LIBS sphere_core)

# trajectory and ground-truth CSV I/O
sphere_add_test(trajectory_io SOURCES trajectory_io_test.cpp LIBS sphere_core)

# synthetic renderer
sphere_add_test(synthetic SOURCES synthetic_scene_test.cpp LIBS sphere_synthetic)
if(TARGET sphere_synth)
  add_test(NAME synthetic/sphere_synth_writes_clip_and_truth
    COMMAND sphere_synth --preset exits --frames 8 --png-frame 3 --format mkv
            -o ${CMAKE_CURRENT_BINARY_DIR}/synth_out)
  add_test(NAME synthetic/sphere_synth_rejects_unknown_preset
    COMMAND sphere_synth --preset no_such_preset --frames 2 -o ${CMAKE_CURRENT_BINARY_DIR}/synth_out)
  set_tests_properties(synthetic/sphere_synth_rejects_unknown_preset PROPERTIES WILL_FAIL TRUE)
  set_tests_properties(synthetic/sphere_synth_writes_clip_and_truth
    synthetic/sphere_synth_rejects_unknown_preset PROPERTIES LABELS unit TIMEOUT 120)
endif()

# metrics and scorer
sphere_add_test(metrics SOURCES metrics_test.cpp LIBS sphere_evaluation)
sphere_add_test(peer_trackers SOURCES peer_trackers_test.cpp LIBS sphere_evaluation)
sphere_add_test(tracking_plots SOURCES tracking_plots_test.cpp LIBS sphere_evaluation)
if(TARGET sphere_eval)
  sphere_add_test(sphere_eval SOURCES sphere_eval_test.cpp LIBS sphere_core)
  target_compile_definitions(sphere_eval_test PRIVATE SPHERE_EVAL_APP="$<TARGET_FILE:sphere_eval>")
  add_dependencies(sphere_eval_test sphere_eval)
endif()

# detectors
sphere_add_test(hsv_detector SOURCES hsv_detector_test.cpp LIBS sphere_core)
sphere_add_test(hough_detector SOURCES hough_detector_test.cpp LIBS sphere_core)
# Own binary: it replaces the global operator new to count allocations.
sphere_add_test(gradient_circle_finder SOURCES gradient_circle_finder_test.cpp
                support/allocation_counter.cpp LIBS sphere_core)
sphere_add_test(circle_refinement SOURCES circle_refinement_test.cpp LIBS sphere_synthetic)
sphere_add_test(segment_sampler SOURCES segment_sampler_test.cpp LIBS sphere_core)
sphere_add_test(look_normal_sums SOURCES look_normal_sums_test.cpp LIBS sphere_core)
sphere_add_test(marker_detector SOURCES marker_detector_test.cpp LIBS sphere_synthetic
  LABELS unit)

# trackers and filter
# The filter's sources are compiled into the test itself as well, with EIGEN_RUNTIME_NO_MALLOC,
# so that Eigen's allocation guard is active inside Predict/Update (the library is built
# without it); these objects take precedence over the archive's.
sphere_add_test(kalman SOURCES kalman_filter_test.cpp ../src/kalman_filter.cpp
  ../src/rts_smoother.cpp LIBS sphere_core)
# -UNDEBUG: Eigen's guard is an eigen_assert, compiled out by NDEBUG in release builds.
target_compile_definitions(kalman_test PRIVATE EIGEN_RUNTIME_NO_MALLOC)
target_compile_options(kalman_test PRIVATE -UNDEBUG)
sphere_add_test(kcf_tracker SOURCES kcf_tracker_test.cpp LIBS sphere_core)
sphere_add_test(point_tracker SOURCES point_tracker_test.cpp LIBS sphere_core)
sphere_add_test(marker_tracker SOURCES marker_tracker_test.cpp
  LIBS sphere_core sphere_synthetic opencv_tracking LABELS unit)
# Own binary: it replaces the global operator new to count allocations.
sphere_add_test(tracker_alloc SOURCES tracker_alloc_test.cpp support/allocation_counter.cpp
                LIBS sphere_core)

# engine
sphere_add_test(engine SOURCES engine_test.cpp support/allocation_counter.cpp LIBS sphere_core sphere_synthetic sphere_evaluation)
sphere_add_test(ncc_matcher SOURCES ncc_matcher_test.cpp support/allocation_counter.cpp
                LIBS sphere_core)
sphere_add_test(engine_presets SOURCES engine_presets_test.cpp
                LIBS sphere_core sphere_synthetic sphere_evaluation LABELS regression TIMEOUT 900)
sphere_add_test(engine_vs_peers SOURCES engine_vs_peers_test.cpp
                LIBS sphere_core sphere_synthetic sphere_evaluation LABELS regression TIMEOUT 900)

# streaming: queue, pool, streaming tracker
sphere_add_test(frame_queue SOURCES frame_queue_test.cpp LIBS sphere_core)
sphere_add_test(frame_pool SOURCES frame_pool_test.cpp support/allocation_counter.cpp LIBS sphere_core)
sphere_add_test(video_source SOURCES video_source_test.cpp LIBS sphere_core)
# streaming_tracker is registered by hand, in three parts, because its realtime runs measure
# latency: they get RUN_SERIAL so that no other test shares the 2 cores meanwhile, and LABELS
# long, the 5 s run too: its verdict depends on the machine's scheduler (a clean-clone CI run
# failed once with p99 5.4 ms because the camera thread itself was late twice; alone on a quiet
# machine it gives p99 2.0-2.4 ms), so it is a measurement, not a default-suite check. One binary, so that building streaming_tracker_test builds them all.
add_executable(streaming_tracker_test streaming_tracker_test.cpp)
sphere_target_defaults(streaming_tracker_test)
target_link_libraries(streaming_tracker_test PRIVATE sphere_core GTest::gtest GTest::gtest_main)
target_compile_definitions(streaming_tracker_test PRIVATE
  SPHERE_REAL_DATA_DIR="${SPHERE_REAL_DATA_DIR}" SPHERE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
gtest_discover_tests(streaming_tracker_test TEST_PREFIX "streaming_tracker/"
  TEST_FILTER "-StreamingTrackerRealtime*:StreamingTrackerSoakLongTest.*" DISCOVERY_MODE PRE_TEST
  PROPERTIES LABELS unit TIMEOUT 300)
gtest_discover_tests(streaming_tracker_test TEST_PREFIX "streaming_tracker/"
  TEST_FILTER "StreamingTrackerRealtimeTest.*" DISCOVERY_MODE PRE_TEST
  PROPERTIES LABELS long RUN_SERIAL TRUE TIMEOUT 300)
gtest_discover_tests(streaming_tracker_test TEST_PREFIX "streaming_tracker/"
  TEST_FILTER "StreamingTrackerRealtimeLongTest.*:StreamingTrackerSoakLongTest.*"
  DISCOVERY_MODE PRE_TEST
  PROPERTIES LABELS long RUN_SERIAL TRUE TIMEOUT 600)

# calibration
if(SPHERE_BUILD_CALIBRATION)
  sphere_add_test(calibration SOURCES calibration_test.cpp
                  LIBS sphere_calib sphere_synthetic sphere_evaluation LABELS unit)
  sphere_add_test(calibration_held_out SOURCES calibration_held_out_test.cpp
                  LIBS sphere_calib sphere_synthetic LABELS long TIMEOUT 1200)
endif()

# comparison suite (sphere_bench)
sphere_add_test(comparison_suite SOURCES comparison_suite_test.cpp LIBS sphere_benchmarking)

# apps end to end
# tracker_app: bad inputs, interruption and library equivalence through the real sphere_tracker
if(TARGET sphere_tracker)
  sphere_add_test(tracker_app SOURCES tracker_app_test.cpp LIBS sphere_tools)
  target_compile_definitions(tracker_app_test PRIVATE SPHERE_TRACKER_APP="$<TARGET_FILE:sphere_tracker>")
  add_dependencies(tracker_app_test sphere_tracker)
endif()

# installed package: a tiny consumer project links the installed static library
add_test(NAME package/consumer_links_installed_library
  COMMAND ${CMAKE_COMMAND}
    -DSPHERE_BUILD_DIR=${PROJECT_BINARY_DIR}
    -DCONSUMER_SOURCE_DIR=${CMAKE_CURRENT_SOURCE_DIR}/consumer
    -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/consumer_work
    -DGENERATOR=${CMAKE_GENERATOR}
    # The consumer is built with this build's flags, so a sanitizer build links its runtime.
    "-DCONSUMER_CXX_FLAGS=${CMAKE_CXX_FLAGS}"
    "-DCONSUMER_LINKER_FLAGS=${CMAKE_EXE_LINKER_FLAGS}"
    -P ${CMAKE_CURRENT_SOURCE_DIR}/consumer/run_consumer_test.cmake)
set_tests_properties(package/consumer_links_installed_library PROPERTIES LABELS unit TIMEOUT 600)

if(SPHERE_BUILD_BENCHMARKS)
  add_subdirectory(benchmarks)
endif()
if(SPHERE_BUILD_FUZZERS)
  add_subdirectory(fuzz)
endif()
