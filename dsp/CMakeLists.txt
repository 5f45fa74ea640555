# dsp/: pure functions and small value types. No threads, no I/O, no logging.
file(GLOB dsp_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
sweepbench_layer_library(sweepbench_dsp SOURCES ${dsp_sources}
  LINKS Eigen3::Eigen PkgConfig::FFTW3)
