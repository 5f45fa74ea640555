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

# Install (GNUInstallDirs) and the Debian package (CPack DEB): README "Install".
# The binaries go to <prefix>/bin; the systemd, udev and /etc paths are absolute (Debian 12's),
# whatever the prefix. `make install` and cpack's preinstall step do not build `all` first (it
# would build every test): the binaries are built first, as the `deb` target below does.
set(CMAKE_SKIP_INSTALL_ALL_DEPENDENCY TRUE)
include(GNUInstallDirs)
set(SWEEPBENCH_CONFDIR "/etc/sweepbench" CACHE PATH "Installed example configs (conffiles)")
set(SWEEPBENCH_SYSTEMD_UNITDIR "/lib/systemd/system" CACHE PATH "systemd system unit directory")
set(SWEEPBENCH_SYSUSERSDIR "/usr/lib/sysusers.d" CACHE PATH "systemd-sysusers snippet directory")
set(SWEEPBENCH_TMPFILESDIR "/usr/lib/tmpfiles.d" CACHE PATH "systemd-tmpfiles snippet directory")
set(SWEEPBENCH_UDEVRULESDIR "/lib/udev/rules.d" CACHE PATH "udev rules directory")

install(TARGETS sweepbenchd sweepbench benchsim RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
# The unit names /usr/bin/sweepbenchd and /usr/share/doc/sweepbench (the package's paths); an
# install to another prefix gets that prefix's (evaluated at install time: cpack installs with
# prefix /usr, `cmake --install --prefix P` with P).
install(CODE "
  set(unit_bindir \"\${CMAKE_INSTALL_PREFIX}/${CMAKE_INSTALL_BINDIR}\")
  set(unit_docdir \"\${CMAKE_INSTALL_PREFIX}/${CMAKE_INSTALL_DOCDIR}\")
  file(READ \"${PROJECT_SOURCE_DIR}/systemd/sweepbenchd.service\" unit)
  string(REPLACE \"=/usr/bin/sweepbenchd \" \"=\${unit_bindir}/sweepbenchd \" unit \"\${unit}\")
  string(REPLACE \"file:/usr/share/doc/sweepbench/\" \"file:\${unit_docdir}/\" unit \"\${unit}\")
  file(WRITE \"${PROJECT_BINARY_DIR}/packaging/sweepbenchd.service\" \"\${unit}\")
")
install(FILES ${PROJECT_BINARY_DIR}/packaging/sweepbenchd.service
        DESTINATION ${SWEEPBENCH_SYSTEMD_UNITDIR})
install(FILES systemd/sweepbench.sysusers.conf DESTINATION ${SWEEPBENCH_SYSUSERSDIR}
        RENAME sweepbench.conf)
install(FILES systemd/sweepbench.tmpfiles.conf DESTINATION ${SWEEPBENCH_TMPFILESDIR}
        RENAME sweepbench.conf)
install(FILES packaging/60-sweepbench.rules DESTINATION ${SWEEPBENCH_UDEVRULESDIR})
# config/ as <confdir>/config/: a bench config copied to <confdir>/bench.json (the unit's) finds
# its "config/imus/...", "config/tables/..." files there, as it does in the source tree.
install(DIRECTORY config/ DESTINATION ${SWEEPBENCH_CONFDIR}/config)
install(FILES README.md DESTINATION ${CMAKE_INSTALL_DOCDIR})
file(GLOB sweepbench_docs CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/docs/*.md)
install(FILES ${sweepbench_docs} DESTINATION ${CMAKE_INSTALL_DOCDIR})

# The .deb: every file under <confdir> is a conffile; postinst creates the user, groups and state
# directory and enables nothing (packaging/). Dependencies: dpkg-shlibdeps over the binaries.
file(GLOB_RECURSE sweepbench_conffiles CONFIGURE_DEPENDS RELATIVE ${PROJECT_SOURCE_DIR}/config
     ${PROJECT_SOURCE_DIR}/config/*)
list(SORT sweepbench_conffiles)
list(TRANSFORM sweepbench_conffiles PREPEND "${SWEEPBENCH_CONFDIR}/config/")
list(JOIN sweepbench_conffiles "\n" sweepbench_conffiles)
file(WRITE ${PROJECT_BINARY_DIR}/packaging/conffiles "${sweepbench_conffiles}\n")
foreach(script postinst prerm postrm)
  configure_file(packaging/${script}.in ${PROJECT_BINARY_DIR}/packaging/${script} @ONLY
                 FILE_PERMISSIONS OWNER_READ OWNER_WRITE OWNER_EXECUTE GROUP_READ GROUP_EXECUTE
                 WORLD_READ WORLD_EXECUTE)
endforeach()

set(CPACK_GENERATOR DEB)
set(CPACK_PACKAGE_NAME sweepbench)
set(CPACK_PACKAGE_VENDOR sweepbench)
set(CPACK_PACKAGE_CONTACT "sweepbench maintainers <sweepbench@localhost>")
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY
    "IMU frequency-response acceptance tests on an angular vibration table")
set(CPACK_PACKAGE_DESCRIPTION "sweepbenchd owns a vibration table, an IMU under test and the \
table's angle feedback and runs swept-sine acceptance tests (Bode magnitude and phase, -3 dB \
bandwidth, verdicts against limits); sweepbench is its command-line client; benchsim is a \
simulated bench speaking the same protocols.")
set(CPACK_PACKAGING_INSTALL_PREFIX /usr)
set(CPACK_STRIP_FILES ON)
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)
set(CPACK_DEBIAN_PACKAGE_SECTION science)
set(CPACK_DEBIAN_PACKAGE_PRIORITY optional)
find_program(SWEEPBENCH_DPKG_SHLIBDEPS dpkg-shlibdeps)
if(SWEEPBENCH_DPKG_SHLIBDEPS)
  set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
else()
  # What dpkg-shlibdeps found on Debian 12 (2026-12-17; scripts/deps.sh installs dpkg-dev).
  set(CPACK_DEBIAN_PACKAGE_DEPENDS "libc6 (>= 2.35), libfmt9 (>= 9.1.0+ds1), libgcc-s1 (>= 4.0), \
libgpiod2 (>= 1.5.1), libmodbus5 (>= 3.0.2), libpq5, libspdlog1.10-fmt9, libsqlite3-0 (>= 3.5.9), \
libstdc++6 (>= 12), libsystemd0")
endif()
set(CPACK_DEBIAN_PACKAGE_RECOMMENDS systemd)
set(CPACK_DEBIAN_PACKAGE_CONTROL_EXTRA
    ${PROJECT_BINARY_DIR}/packaging/conffiles ${PROJECT_BINARY_DIR}/packaging/postinst
    ${PROJECT_BINARY_DIR}/packaging/prerm ${PROJECT_BINARY_DIR}/packaging/postrm)
set(CPACK_DEBIAN_PACKAGE_CONTROL_STRICT_PERMISSION TRUE)
include(CPack)
# `cmake --build BUILD --target deb`: the three binaries, then BUILD/packages/sweepbench_*.deb.
add_custom_target(deb
  COMMAND ${CMAKE_CPACK_COMMAND} -G DEB --config ${PROJECT_BINARY_DIR}/CPackConfig.cmake
          -B ${PROJECT_BINARY_DIR}/packages
  WORKING_DIRECTORY ${PROJECT_BINARY_DIR}
  COMMENT "cpack -G DEB"
  VERBATIM)
add_dependencies(deb sweepbenchd sweepbench benchsim)
