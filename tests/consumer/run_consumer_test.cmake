# Installs the build tree into a scratch prefix, builds tests/consumer against it with
# find_package(SphereTracker), runs it and checks its output. Also checks that the installed
# config files hold no absolute path of the build machine.
file(REMOVE_RECURSE "${WORK_DIR}")
set(prefix "${WORK_DIR}/prefix")

function(run)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "command failed (${rc}): ${ARGN}\n${out}\n${err}")
  endif()
  set(last_output "${out}" PARENT_SCOPE)
endfunction()

run(${CMAKE_COMMAND} --install "${SPHERE_BUILD_DIR}" --prefix "${prefix}")

file(GLOB_RECURSE config_files "${prefix}/lib/cmake/SphereTracker/*.cmake")
if(NOT config_files)
  message(FATAL_ERROR "no SphereTrackerConfig.cmake installed under ${prefix}")
endif()
get_filename_component(source_root "${CONSUMER_SOURCE_DIR}/../.." ABSOLUTE)
foreach(f IN LISTS config_files)
  file(READ "${f}" text)
  foreach(bad IN ITEMS "${SPHERE_BUILD_DIR}" "${source_root}" "${prefix}")
    string(FIND "${text}" "${bad}" at)
    if(NOT at EQUAL -1)
      message(FATAL_ERROR "installed ${f} holds the absolute path ${bad}")
    endif()
  endforeach()
endforeach()
if(NOT EXISTS "${prefix}/lib/libsphere_core.a")
  message(FATAL_ERROR "static library libsphere_core.a was not installed")
endif()

run(${CMAKE_COMMAND} -S "${CONSUMER_SOURCE_DIR}" -B "${WORK_DIR}/build" -G "${GENERATOR}"
    -DCMAKE_BUILD_TYPE=Release -DCMAKE_PREFIX_PATH=${prefix}
    "-DCMAKE_CXX_FLAGS=${CONSUMER_CXX_FLAGS}" "-DCMAKE_EXE_LINKER_FLAGS=${CONSUMER_LINKER_FLAGS}")
run(${CMAKE_COMMAND} --build "${WORK_DIR}/build")
run("${WORK_DIR}/build/consumer")
string(REGEX MATCH "^sphere [0-9]+\\.[0-9]+\\.[0-9]+ status predicted" ok "${last_output}")
if(NOT ok)
  message(FATAL_ERROR "consumer printed an unexpected line: '${last_output}'")
endif()
message(STATUS "consumer: ${last_output}")
