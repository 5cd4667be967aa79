# Libraries. Layers point one way:
#   core types -> detectors / trackers / filter -> engine -> streaming
#   synthetic (renderer) and evaluation (metrics, OpenCV peers) sit beside the core;
#   calibration (Ceres) sits beside the engine and is never linked by sphere_core.
# Each component adds its sources in its own block below, so that parallel work merges cleanly.

configure_file("${PROJECT_SOURCE_DIR}/cmake/version.hpp.in"
               "${PROJECT_BINARY_DIR}/include/sphere/version.hpp" @ONLY)

# ---------------------------------------------------------------------------
# sphere_core: the real-time engine. OpenCV + Eigen only.
# ---------------------------------------------------------------------------
add_library(sphere_core STATIC)
add_library(SphereTracker::core ALIAS sphere_core)
sphere_target_defaults(sphere_core)
target_include_directories(sphere_core PUBLIC
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include>
  $<BUILD_INTERFACE:${PROJECT_BINARY_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(sphere_core PUBLIC
  opencv_core opencv_imgproc opencv_video opencv_videoio opencv_imgcodecs opencv_tracking
  Eigen3::Eigen Threads::Threads)
set_target_properties(sphere_core PROPERTIES EXPORT_NAME core)

# core types
target_sources(sphere_core PRIVATE types.cpp frame_format.cpp)

# trajectory and ground-truth CSV I/O

# detectors: HSV, Hough, sub-pixel refinement, combined

# trackers and filter: Kalman + RTS, LK point tracker, KCF, combined tracker

# engine and its config file

# streaming: frame queue, frame pool, streaming tracker
# (frame_queue.hpp and frame_result.hpp are header-only)
target_sources(sphere_core PRIVATE frame_pool.cpp streaming_tracker.cpp video_source.cpp)

# ---------------------------------------------------------------------------
# sphere_synthetic: renders marker sequences with exact ground truth.
# ---------------------------------------------------------------------------

# ---------------------------------------------------------------------------
# sphere_evaluation: metrics, plots and the OpenCV peer trackers, scored alike.
# ---------------------------------------------------------------------------

# ---------------------------------------------------------------------------
# sphere_calib: offline calibration with Ceres. Never linked by sphere_core.
# ---------------------------------------------------------------------------

install(TARGETS sphere_core EXPORT SphereTrackerTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
