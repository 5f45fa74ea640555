cmake_minimum_required(VERSION 3.25)
project(sweepbench VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()

# SWEEPBENCH_SANITIZE: "" | "address,undefined" | "thread"
set(SWEEPBENCH_SANITIZE "" CACHE STRING "Sanitizers to build with")
option(SWEEPBENCH_FUZZ "Build libFuzzer targets (clang only)" OFF)
option(SWEEPBENCH_BENCHMARKS "Build Google Benchmark targets" ON)
# The project's own code (every target below: libraries, binaries, tests, benchmarks, fuzzers)
# builds without warnings under these flags, with g++ and clang++; a warning fails the build.
# Third-party headers come in as system includes (imported targets), which compilers do not
# warn about. -DSWEEPBENCH_WERROR=OFF keeps the warnings but lets the build go on (a newer
# compiler with new warnings, say).
option(SWEEPBENCH_WERROR "Treat warnings in the project's own code as errors" ON)

add_compile_options(-Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion)
if(SWEEPBENCH_WERROR)
  add_compile_options(-Werror)
endif()
if(SWEEPBENCH_SANITIZE)
  add_compile_options(-fsanitize=${SWEEPBENCH_SANITIZE} -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=${SWEEPBENCH_SANITIZE})
endif()

find_package(PkgConfig REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(nlohmann_json 3.11 REQUIRED)
find_package(spdlog REQUIRED)
find_package(CLI11 REQUIRED)
find_package(Threads REQUIRED)
pkg_check_modules(FFTW3 REQUIRED IMPORTED_TARGET fftw3)
pkg_check_modules(MODBUS REQUIRED IMPORTED_TARGET libmodbus)
pkg_check_modules(GPIOD REQUIRED IMPORTED_TARGET libgpiodcxx)
pkg_check_modules(SYSTEMD REQUIRED IMPORTED_TARGET libsystemd)

# Software version and the folder the binaries live in, for reports and for
# `sweepbench simulate` finding `benchsim` beside itself.
add_compile_definitions(SWEEPBENCH_VERSION="${PROJECT_VERSION}"
                        SWEEPBENCH_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# A layer's library: STATIC from its .cpp files, INTERFACE while it has none yet.
function(sweepbench_layer_library name)
  cmake_parse_arguments(L "" "" "SOURCES;LINKS" ${ARGN})
  if(L_SOURCES)
    add_library(${name} STATIC ${L_SOURCES})
    target_include_directories(${name} PUBLIC ${PROJECT_SOURCE_DIR})
    target_link_libraries(${name} PUBLIC ${L_LINKS})
  else()
    add_library(${name} INTERFACE)
    target_include_directories(${name} INTERFACE ${PROJECT_SOURCE_DIR})
    target_link_libraries(${name} INTERFACE ${L_LINKS})
  endif()
endfunction()

# Layers (DESIGN.md): daemon -> drivers, dsp; sim -> drivers' wire layer (sweepbench_wire), dsp;
# drivers, dsp -> nothing of ours.
add_subdirectory(dsp)
add_subdirectory(drivers)
add_subdirectory(sim)
add_subdirectory(daemon)

include(CTest)
if(BUILD_TESTING)
  add_subdirectory(tests)
endif()
