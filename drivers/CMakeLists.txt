# drivers/: device interfaces, real implementations, wire codecs, rings. Nothing of ours below.
file(GLOB drivers_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
sweepbench_layer_library(sweepbench_drivers SOURCES ${drivers_sources}
  LINKS nlohmann_json::nlohmann_json PkgConfig::MODBUS PkgConfig::GPIOD Threads::Threads)
