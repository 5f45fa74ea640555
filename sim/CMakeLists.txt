# sim/: the physical world and the simulated devices. May use drivers (codecs) and dsp (sweep law).
file(GLOB sim_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(FILTER sim_sources EXCLUDE REGEX ".*/benchsim_main\\.cpp$")
sweepbench_layer_library(sweepbench_sim SOURCES ${sim_sources}
  LINKS sweepbench_dsp sweepbench_drivers nlohmann_json::nlohmann_json PkgConfig::MODBUS
        Threads::Threads)
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/benchsim_main.cpp)
  add_executable(benchsim benchsim_main.cpp)
  target_link_libraries(benchsim PRIVATE sweepbench_sim CLI11::CLI11)
endif()
