cmake_minimum_required(VERSION 3.22)
project(SphereTracker VERSION 0.1.0 LANGUAGES CXX
        DESCRIPTION "Detection and tracking of sphere markers in high-speed video")

# Options default on only when this is the top-level project, so a lab that
# add_subdirectory()s us does not build our tests and apps.
if(CMAKE_SOURCE_DIR STREQUAL PROJECT_SOURCE_DIR)
  set(SPHERE_TOP_LEVEL ON)
else()
  set(SPHERE_TOP_LEVEL OFF)
endif()
option(SPHERE_BUILD_TESTS "Build the GoogleTest suites" ${SPHERE_TOP_LEVEL})
option(SPHERE_BUILD_APPS "Build the command-line tools" ${SPHERE_TOP_LEVEL})
option(SPHERE_BUILD_BENCHMARKS "Build the Google Benchmark binaries" ${SPHERE_TOP_LEVEL})
option(SPHERE_BUILD_CALIBRATION "Build the Ceres-based calibration library" ON)
option(SPHERE_BUILD_FUZZERS "Build libFuzzer targets (needs clang)" OFF)
option(SPHERE_WERROR "Treat warnings as errors" OFF)

list(APPEND CMAKE_MODULE_PATH "${PROJECT_SOURCE_DIR}/cmake")
include(SphereWarnings)
include(GNUInstallDirs)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

find_package(OpenCV 4.5 REQUIRED COMPONENTS core imgproc imgcodecs videoio video tracking plot)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(Threads REQUIRED)
if(SPHERE_BUILD_CALIBRATION)
  find_package(Ceres 2.0 REQUIRED)
endif()

add_subdirectory(src)
if(SPHERE_BUILD_APPS)
  find_package(CLI11 2.0 REQUIRED)
  add_subdirectory(apps)
endif()
if(SPHERE_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

# ---- Installed package: find_package(SphereTracker) from another project ----
include(CMakePackageConfigHelpers)
set(SPHERE_CMAKE_INSTALL_DIR "${CMAKE_INSTALL_LIBDIR}/cmake/SphereTracker")
install(DIRECTORY include/sphere DESTINATION "${CMAKE_INSTALL_INCLUDEDIR}")
install(FILES "${PROJECT_BINARY_DIR}/include/sphere/version.hpp"
        DESTINATION "${CMAKE_INSTALL_INCLUDEDIR}/sphere")
install(EXPORT SphereTrackerTargets NAMESPACE SphereTracker::
        DESTINATION "${SPHERE_CMAKE_INSTALL_DIR}")
configure_package_config_file(cmake/SphereTrackerConfig.cmake.in
  "${PROJECT_BINARY_DIR}/SphereTrackerConfig.cmake"
  INSTALL_DESTINATION "${SPHERE_CMAKE_INSTALL_DIR}")
write_basic_package_version_file("${PROJECT_BINARY_DIR}/SphereTrackerConfigVersion.cmake"
  COMPATIBILITY SameMinorVersion)
install(FILES "${PROJECT_BINARY_DIR}/SphereTrackerConfig.cmake"
              "${PROJECT_BINARY_DIR}/SphereTrackerConfigVersion.cmake"
        DESTINATION "${SPHERE_CMAKE_INSTALL_DIR}")
