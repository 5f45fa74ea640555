# sim/: the physical world and the simulated devices. May use drivers' wire layer (codecs: the
# sweepbench_wire target) and dsp (sweep law); never the device drivers.
file(GLOB sim_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(FILTER sim_sources EXCLUDE REGEX ".*/benchsim_main\\.cpp$")
sweepbench_layer_library(sweepbench_sim SOURCES ${sim_sources}
  LINKS sweepbench_dsp sweepbench_wire nlohmann_json::nlohmann_json PkgConfig::MODBUS
        Threads::Threads)
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/benchsim_main.cpp)
  add_executable(benchsim benchsim_main.cpp)
  target_link_libraries(benchsim PRIVATE sweepbench_sim CLI11::CLI11)
endif()

# The layer rule as a build step: every file of sim/ includes from drivers/ only the headers of
# sweepbench_wire (check_wire_includes.cmake); re-run whenever a file of sim/ changes.
file(GLOB sim_files CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp
     ${CMAKE_CURRENT_SOURCE_DIR}/*.h)
string(REPLACE ";" "|" sim_files_arg "${sim_files}")
string(REPLACE ";" "|" wire_headers_arg "${sweepbench_wire_headers}")
set(wire_check_stamp ${CMAKE_CURRENT_BINARY_DIR}/sim_wire_includes.stamp)
add_custom_command(OUTPUT ${wire_check_stamp}
  COMMAND ${CMAKE_COMMAND} "-DSOURCES=${sim_files_arg}" "-DALLOWED=${wire_headers_arg}"
          -DSTAMP=${wire_check_stamp} -P ${CMAKE_CURRENT_SOURCE_DIR}/check_wire_includes.cmake
  DEPENDS ${sim_files} ${CMAKE_CURRENT_SOURCE_DIR}/check_wire_includes.cmake
  COMMENT "Checking that sim/ includes only the wire layer of drivers/"
  VERBATIM)
add_custom_target(sweepbench_sim_wire_includes DEPENDS ${wire_check_stamp})
add_dependencies(sweepbench_sim sweepbench_sim_wire_includes)
