# One GoogleTest binary per component, registered as `component/Suite.Test`, so that
# `ctest -R kalman` selects one component. Labels:
#   unit        fast tests, part of the default run
#   regression  longer accuracy runs on synthetic presets (still in the default run when fast)
#   long        soak and long regression runs, excluded by the presets' default filter
#   real        tests on ../shared/data/real (skip when the folder is absent)
find_package(GTest REQUIRED)
include(GoogleTest)

set(SPHERE_REAL_DATA_DIR "${PROJECT_SOURCE_DIR}/../shared/data/real" CACHE PATH
    "Real footage for optional checks; tests skip when it is absent")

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

# trajectory and ground-truth CSV I/O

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

# detectors
sphere_add_test(hsv_detector SOURCES hsv_detector_test.cpp LIBS sphere_core)
sphere_add_test(hough_detector SOURCES hough_detector_test.cpp LIBS sphere_core)
sphere_add_test(circle_refinement SOURCES circle_refinement_test.cpp LIBS sphere_synthetic)
sphere_add_test(marker_detector SOURCES marker_detector_test.cpp LIBS sphere_synthetic
  LABELS "unit;regression;real")

# trackers and filter

# engine

# streaming: queue, pool, streaming tracker

# calibration

# apps end to end

# installed package: a tiny consumer project links the installed static library
add_test(NAME package/consumer_links_installed_library
  COMMAND ${CMAKE_COMMAND}
    -DSPHERE_BUILD_DIR=${PROJECT_BINARY_DIR}
    -DCONSUMER_SOURCE_DIR=${CMAKE_CURRENT_SOURCE_DIR}/consumer
    -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/consumer_work
    -DGENERATOR=${CMAKE_GENERATOR}
    -P ${CMAKE_CURRENT_SOURCE_DIR}/consumer/run_consumer_test.cmake)
set_tests_properties(package/consumer_links_installed_library PROPERTIES LABELS unit TIMEOUT 600)

if(SPHERE_BUILD_BENCHMARKS)
  add_subdirectory(benchmarks)
endif()
if(SPHERE_BUILD_FUZZERS)
  add_subdirectory(fuzz)
endif()
