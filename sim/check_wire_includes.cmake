# Build-time check (sim/CMakeLists.txt): sim/ may include from drivers/ only the wire layer's
# headers (DESIGN.md "Layout and dependency direction"). Linking sweepbench_wire alone catches
# a use of a driver's compiled code; this also catches the header-only parts (drivers/device.h,
# drivers/spsc_ring.h, inline functions of a driver header).
# Arguments: -DSOURCES=a.cpp|b.h|... -DALLOWED=can_codec.h|... -DSTAMP=<file to touch on success>
cmake_minimum_required(VERSION 3.25)
string(REPLACE "|" ";" sources "${SOURCES}")
string(REPLACE "|" ";" allowed "${ALLOWED}")
set(bad "")
foreach(file IN LISTS sources)
  file(STRINGS "${file}" lines REGEX "^[ \t]*#[ \t]*include[ \t]*[\"<]drivers/")
  foreach(line IN LISTS lines)
    string(REGEX REPLACE "^[ \t]*#[ \t]*include[ \t]*[\"<]drivers/([^\">]+)[\">].*$" "\\1" header
           "${line}")
    if(NOT header IN_LIST allowed)
      string(APPEND bad "\n  ${file}: drivers/${header}")
    endif()
  endforeach()
endforeach()
if(bad)
  message(FATAL_ERROR "sim/ may include only the wire layer of drivers/ (sweepbench_wire, "
                      "drivers/CMakeLists.txt), not:${bad}")
endif()
file(TOUCH "${STAMP}")
