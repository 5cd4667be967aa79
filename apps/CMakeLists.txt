# Command-line tools. Each app is one file; its logic lives in the libraries.
function(sphere_add_app name)
  cmake_parse_arguments(APP "" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${APP_SOURCES})
  sphere_target_defaults(${name})
  target_link_libraries(${name} PRIVATE ${APP_LIBS} CLI11::CLI11)
endfunction()

# sphere_tracker: track markers in a recorded video
sphere_add_app(sphere_tracker SOURCES sphere_tracker.cpp LIBS sphere_tools)

# sphere_synth: render synthetic sequences
sphere_add_app(sphere_synth SOURCES sphere_synth.cpp LIBS sphere_synthetic)
install(TARGETS sphere_synth RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

# sphere_eval: score trajectories against ground truth
sphere_add_app(sphere_eval SOURCES sphere_eval.cpp LIBS sphere_evaluation)
install(TARGETS sphere_eval RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

# sphere_calibrate: learn a config from annotated frames
if(SPHERE_BUILD_CALIBRATION)
  sphere_add_app(sphere_calibrate SOURCES sphere_calibrate.cpp LIBS sphere_calib)
  install(TARGETS sphere_calibrate RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
endif()

# sphere_bench: the comparison suite
sphere_add_app(sphere_bench SOURCES sphere_bench.cpp LIBS sphere_benchmarking)

install(TARGETS sphere_tracker RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
