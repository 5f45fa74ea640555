# dsp/: pure functions and small value types. No threads, no I/O, no logging.
file(GLOB dsp_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
sweepbench_layer_library(sweepbench_dsp SOURCES ${dsp_sources}
  LINKS Eigen3::Eigen PkgConfig::FFTW3)
# The Morlet sums' 4-lane inner loop (dsp/morlet_avx2.cpp), chosen at run time on x86-64 CPUs
# with AVX2 and FMA; the rest of the library stays baseline x86-64.
if(CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64|amd64)$")
  set_source_files_properties(${CMAKE_CURRENT_SOURCE_DIR}/morlet_avx2.cpp
    PROPERTIES COMPILE_OPTIONS "-mavx2;-mfma")
  target_compile_definitions(sweepbench_dsp PRIVATE SWEEPBENCH_MORLET_AVX2)
endif()
