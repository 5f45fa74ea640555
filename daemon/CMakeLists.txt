# daemon/: the service and the CLI, in rooms (docs/architecture.md "Folders and targets").
# Each room is one library; the arrows run one way:
#   cli, service -> run -> session, analysis, report -> record, config -> drivers, dsp
#   cli, run, service -> results -> record, config
# sweepbench_daemon is all of them, for tests and tools that use several.
function(sweepbench_room name dir)
  file(GLOB srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/*.cpp)
  list(FILTER srcs EXCLUDE REGEX ".*/(.*_main|control_request)\\.cpp$")
  sweepbench_layer_library(${name} SOURCES ${srcs} LINKS ${ARGN})
endfunction()

# config/: the bench config and the test config (parse, check, hash).
sweepbench_room(sweepbench_config config sweepbench_drivers sweepbench_dsp nlohmann_json::nlohmann_json)
# record/: the run directory's writer (recorder, CSV streams), the disk (atomic writes, space).
sweepbench_room(sweepbench_record record sweepbench_drivers nlohmann_json::nlohmann_json spdlog::spdlog)
# analysis/: a recorded run analysed offline (streams -> Bode -> summary), calibration.
sweepbench_room(sweepbench_analysis analysis sweepbench_record sweepbench_config sweepbench_dsp)
# report/: verdicts against the limits, report.json, the HTML report and its plots, the run's
# traceability block (report/traceability.cpp, picked up by the room's glob).
sweepbench_room(sweepbench_report report sweepbench_analysis sweepbench_record sweepbench_config)
# The build id in every report's traceability: `git describe` of the source tree at configure
# time (no network), "unknown" outside a git checkout or without git. Only traceability.cpp gets
# it, so a new id rebuilds one file.
set(sweepbench_build_id "unknown")
find_package(Git QUIET)
if(GIT_FOUND)
  execute_process(COMMAND ${GIT_EXECUTABLE} -C ${PROJECT_SOURCE_DIR} describe --always --dirty --abbrev=12
                  OUTPUT_VARIABLE sweepbench_git_describe OUTPUT_STRIP_TRAILING_WHITESPACE
                  RESULT_VARIABLE sweepbench_git_rc ERROR_QUIET)
  if(sweepbench_git_rc EQUAL 0 AND sweepbench_git_describe MATCHES "^[A-Za-z0-9._+-]+$")
    set(sweepbench_build_id "${sweepbench_git_describe}")
  endif()
endif()
message(STATUS "sweepbench build id: ${sweepbench_build_id}")
set_source_files_properties(${CMAKE_CURRENT_SOURCE_DIR}/report/traceability.cpp PROPERTIES
  COMPILE_DEFINITIONS "SWEEPBENCH_BUILD_ID=\"${sweepbench_build_id}\"")
# session/: one bench's device set (build, configure, activate, settle, drain, teardown), capture.
sweepbench_room(sweepbench_session session sweepbench_record sweepbench_config sweepbench_drivers
                spdlog::spdlog Threads::Threads)
# results/: the bench's results index (SQLite), its outbox and the fleet database (libpq):
# docs/results.md.
find_package(SQLite3 REQUIRED)
pkg_check_modules(LIBPQ REQUIRED IMPORTED_TARGET libpq)
sweepbench_room(sweepbench_results results sweepbench_report sweepbench_record sweepbench_config SQLite::SQLite3
                PkgConfig::LIBPQ nlohmann_json::nlohmann_json spdlog::spdlog Threads::Threads)
# run/: the daemon's run state machine, its live Bode worker.
sweepbench_room(sweepbench_run run sweepbench_session sweepbench_analysis sweepbench_report
                sweepbench_results spdlog::spdlog Threads::Threads)
# service/: the control protocol (requests, replies: its own target, the CLI speaks it too),
# the socket, sd_notify.
sweepbench_layer_library(sweepbench_protocol SOURCES service/control_request.cpp
  LINKS sweepbench_wire nlohmann_json::nlohmann_json)
sweepbench_room(sweepbench_service service sweepbench_protocol sweepbench_run PkgConfig::SYSTEMD)
# cli/: the sweepbench command's client of the socket.
sweepbench_room(sweepbench_cli cli sweepbench_protocol CLI11::CLI11)

add_library(sweepbench_daemon INTERFACE)
target_link_libraries(sweepbench_daemon INTERFACE sweepbench_cli sweepbench_service sweepbench_protocol sweepbench_run
  sweepbench_session sweepbench_report sweepbench_analysis sweepbench_record sweepbench_config
  sweepbench_results)

add_executable(sweepbench cli/sweepbench_main.cpp)
target_link_libraries(sweepbench PRIVATE sweepbench_cli sweepbench_session sweepbench_analysis
  sweepbench_report sweepbench_results CLI11::CLI11)
add_executable(sweepbenchd service/sweepbenchd_main.cpp)
target_link_libraries(sweepbenchd PRIVATE sweepbench_service sweepbench_results CLI11::CLI11)

# plan/: `sweepbench plan`, the shortest sweep that meets a test's accuracy need (docs/plan.md):
# synthetic recordings (sim/) analysed and judged as the daemon does.
sweepbench_room(sweepbench_plan plan sweepbench_report sweepbench_analysis sweepbench_config
                sweepbench_sim CLI11::CLI11)
target_link_libraries(sweepbench PRIVATE sweepbench_plan)
