# daemon/: config, run state machine, recorder, analysis orchestration, reports, socket, CLI.
file(GLOB daemon_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(FILTER daemon_sources EXCLUDE REGEX ".*/(sweepbenchd_main|sweepbench_main)\\.cpp$")
sweepbench_layer_library(sweepbench_daemon SOURCES ${daemon_sources}
  LINKS sweepbench_dsp sweepbench_drivers nlohmann_json::nlohmann_json spdlog::spdlog
        PkgConfig::SYSTEMD Threads::Threads)
add_executable(sweepbench sweepbench_main.cpp)
target_link_libraries(sweepbench PRIVATE sweepbench_daemon CLI11::CLI11)
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/sweepbenchd_main.cpp)
  add_executable(sweepbenchd sweepbenchd_main.cpp)
  target_link_libraries(sweepbenchd PRIVATE sweepbench_daemon CLI11::CLI11)
endif()
