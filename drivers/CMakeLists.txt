# drivers/: device interfaces, real implementations, wire codecs, rings. Nothing of ours below.
#
# Two targets. sweepbench_wire is the pure part (no threads of its own, no device I/O, no
# libmodbus or libgpiod): the wire codecs and the small value types and formats the simulator
# and the daemon share. sweepbench_drivers is the rest (the device drivers), on top of it.
# sim/ links only sweepbench_wire, and sim/CMakeLists.txt checks that it includes nothing else
# from drivers/ (sweepbench_wire_headers below), so "sim uses only the wire codecs" is a build
# rule.
set(sweepbench_wire_sources
  can_codec.cpp config_json.cpp crc16.cpp crc32.cpp iio_scan.cpp imu_frame_codec.cpp
  motion_limits.cpp register_map.cpp stream_csv.cpp)
# Every header of the wire layer: the .cpp files' headers and the header-only ones. threads.h
# (the thread table) is header-only and pure, and benchsim names its threads from it.
set(sweepbench_wire_headers
  can_codec.h config_json.h crc16.h crc32.h iio_scan.h imu_frame_codec.h monotonic_clock.h
  motion_limits.h register_map.h sample_counter.h samples.h stream_csv.h threads.h wire_bytes.h
  PARENT_SCOPE)
list(TRANSFORM sweepbench_wire_sources PREPEND ${CMAKE_CURRENT_SOURCE_DIR}/)
sweepbench_layer_library(sweepbench_wire SOURCES ${sweepbench_wire_sources}
  LINKS nlohmann_json::nlohmann_json)

file(GLOB drivers_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(REMOVE_ITEM drivers_sources ${sweepbench_wire_sources})
sweepbench_layer_library(sweepbench_drivers SOURCES ${drivers_sources}
  LINKS sweepbench_wire nlohmann_json::nlohmann_json PkgConfig::MODBUS PkgConfig::GPIOD
        Threads::Threads)
