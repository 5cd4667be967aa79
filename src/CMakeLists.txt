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
target_sources(sphere_core PRIVATE types.cpp frame_format.cpp assignment.cpp)

# trajectory and ground-truth CSV I/O
target_sources(sphere_core PRIVATE trajectory_io.cpp)

# detectors: HSV, Hough, sub-pixel refinement, combined
target_sources(sphere_core PRIVATE
  hsv_detector.cpp hough_detector.cpp circle_refinement.cpp segment_sampler.cpp
  marker_detector.cpp)
target_sources(sphere_core PRIVATE gradient_circle_finder.cpp)

# trackers and filter: Kalman + RTS, LK point tracker, KCF, combined tracker
target_sources(sphere_core PRIVATE kalman_filter.cpp rts_smoother.cpp patch_sampling.cpp
  real_fft2d.cpp patch_lk.cpp kcf_tracker.cpp point_tracker.cpp marker_tracker.cpp)

# engine and its config file
target_sources(sphere_core PRIVATE engine.cpp engine_config.cpp)
target_sources(sphere_core PRIVATE ncc_matcher.cpp)

# streaming: frame queue, frame pool, streaming tracker
# (frame_queue.hpp and frame_result.hpp are header-only)
target_sources(sphere_core PRIVATE frame_pool.cpp streaming_tracker.cpp video_source.cpp)

# ---------------------------------------------------------------------------
# sphere_synthetic: renders marker sequences with exact ground truth.
# ---------------------------------------------------------------------------
add_library(sphere_synthetic STATIC)
add_library(SphereTracker::synthetic ALIAS sphere_synthetic)
sphere_target_defaults(sphere_synthetic)
target_sources(sphere_synthetic PRIVATE
  synthetic_scene.cpp synthetic_render.cpp synthetic_presets.cpp synthetic_clip.cpp)
target_link_libraries(sphere_synthetic PUBLIC sphere_core)
set_target_properties(sphere_synthetic PROPERTIES EXPORT_NAME synthetic)
install(TARGETS sphere_synthetic EXPORT SphereTrackerTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})

# ---------------------------------------------------------------------------
# sphere_evaluation: metrics, plots and the OpenCV peer trackers, scored alike.
# ---------------------------------------------------------------------------
add_library(sphere_evaluation STATIC metrics.cpp peer_trackers.cpp tracking_plots.cpp)
add_library(SphereTracker::evaluation ALIAS sphere_evaluation)
sphere_target_defaults(sphere_evaluation)
target_link_libraries(sphere_evaluation PUBLIC sphere_core)
set_target_properties(sphere_evaluation PROPERTIES EXPORT_NAME evaluation)
install(TARGETS sphere_evaluation EXPORT SphereTrackerTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})

# ---------------------------------------------------------------------------
# sphere_benchmarking: the comparison suite behind sphere_bench (engine vs OpenCV peers vs
# per-frame Hough, brightness study), so a test can run a tiny configuration.
# ---------------------------------------------------------------------------
add_library(sphere_benchmarking STATIC comparison_suite.cpp)
sphere_target_defaults(sphere_benchmarking)
target_link_libraries(sphere_benchmarking PUBLIC sphere_evaluation sphere_synthetic sphere_core)

# ---------------------------------------------------------------------------
# sphere_calib: offline calibration with Ceres. Never linked by sphere_core.
# ---------------------------------------------------------------------------
if(SPHERE_BUILD_CALIBRATION)
  add_library(sphere_calib STATIC
    hsv_signature_fit.cpp hough_parameter_search.cpp kalman_noise_fit.cpp calibration.cpp)
  add_library(SphereTracker::calib ALIAS sphere_calib)
  sphere_target_defaults(sphere_calib)
  target_link_libraries(sphere_calib PUBLIC sphere_core Ceres::ceres)
  set_target_properties(sphere_calib PROPERTIES EXPORT_NAME calib)
  install(TARGETS sphere_calib EXPORT SphereTrackerTargets
          ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
endif()

# ---------------------------------------------------------------------------
# sphere_tools: the work of the command-line tools, as functions tests can call.
# ---------------------------------------------------------------------------
add_library(sphere_tools STATIC tracker_app.cpp)
sphere_target_defaults(sphere_tools)
target_link_libraries(sphere_tools PUBLIC sphere_core)

install(TARGETS sphere_core EXPORT SphereTrackerTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
