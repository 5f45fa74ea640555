find_package(GTest REQUIRED)
include(GoogleTest)

# One test executable per layer; files are picked up by glob so each layer's tests live together.
function(sweepbench_add_test_dir dir libs label)
  file(GLOB srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/*.cpp)
  if(srcs)
    add_executable(test_${dir} ${srcs})
    target_link_libraries(test_${dir} PRIVATE ${libs} GTest::gtest GTest::gtest_main GTest::gmock)
    target_compile_definitions(test_${dir} PRIVATE
      SWEEPBENCH_BINARY_DIR="${PROJECT_BINARY_DIR}")
    set_target_properties(test_${dir} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
    # End-to-end tests run benchsim in real time: one at a time, so that parallel tests do not
    # starve their readers (they assert no deadlines, but a starved reader loses FIFO data).
    if(label STREQUAL "e2e")
      gtest_discover_tests(test_${dir} PROPERTIES LABELS ${label} RUN_SERIAL TRUE DISCOVERY_TIMEOUT 60)
    else()
      gtest_discover_tests(test_${dir} PROPERTIES LABELS ${label} DISCOVERY_TIMEOUT 60)
    endif()
  endif()
endfunction()

# Shared by the accuracy suite and the main job's report: comparison with exact truth.
add_library(sweepbench_test_support STATIC support/accuracy_check.cpp support/uncertainty_check.cpp)
target_include_directories(sweepbench_test_support PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(sweepbench_test_support PUBLIC sweepbench_daemon sweepbench_sim)

# Prints the paper's Table 1 with truth from a scenario and results from `sweepbench analyze`.
add_executable(accuracy_report tools/accuracy_report.cpp)
target_link_libraries(accuracy_report PRIVATE sweepbench_test_support CLI11::CLI11)
# The Monte Carlo check of the points' own sigma at a size CI cannot afford (docs/analysis.md).
add_executable(uncertainty_report tools/uncertainty_report.cpp)
target_link_libraries(uncertainty_report PRIVATE sweepbench_test_support CLI11::CLI11)

sweepbench_add_test_dir(dsp "sweepbench_dsp" unit)
sweepbench_add_test_dir(sim "sweepbench_sim" unit)
sweepbench_add_test_dir(drivers "sweepbench_drivers;sweepbench_sim" unit)
sweepbench_add_test_dir(daemon "sweepbench_test_support" unit)
sweepbench_add_test_dir(accuracy "sweepbench_test_support" accuracy)
sweepbench_add_test_dir(e2e "sweepbench_daemon;sweepbench_sim" e2e)

# report.html looked at in a real browser: the report files of a short simulated run
# (tests/daemon/test_report.cpp, ReportFiles.ShortSimulatedRun*, kept in report-html/) rendered by
# headless Chromium (scripts/check_report_html.sh; the screenshot stays beside them). Skipped
# (exit 77) where chromium is not installed; scripts/deps.sh installs it, so CI runs it.
set(report_html_dir ${CMAKE_CURRENT_BINARY_DIR}/report-html)
add_test(NAME report_html_renders_in_chromium
  COMMAND bash -c "\"$1\" --gtest_brief=1 --gtest_filter='ReportFiles.ShortSimulatedRun*' && \"$2\" \"$3/report.html\" \"$3/screenshot.png\""
          bash $<TARGET_FILE:test_daemon> ${PROJECT_SOURCE_DIR}/scripts/check_report_html.sh
          ${report_html_dir})
set_tests_properties(report_html_renders_in_chromium PROPERTIES
  LABELS e2e RUN_SERIAL TRUE SKIP_RETURN_CODE 77 TIMEOUT 300
  ENVIRONMENT SWEEPBENCH_REPORT_DIR=${report_html_dir})

# docs/daemon.md's "Try it" block as written, then the operator commands the docs show.
add_test(NAME docs_try_it COMMAND ${PROJECT_SOURCE_DIR}/scripts/docs_try_it.sh ${PROJECT_BINARY_DIR})
set_tests_properties(docs_try_it PROPERTIES LABELS e2e RUN_SERIAL TRUE TIMEOUT 120)

if(SWEEPBENCH_BENCHMARKS AND NOT SWEEPBENCH_SANITIZE)
  find_package(benchmark REQUIRED)
  file(GLOB bench_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench/*.cpp)
  foreach(src ${bench_srcs})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE sweepbench_daemon sweepbench_sim benchmark::benchmark)
  endforeach()
endif()

if(SWEEPBENCH_FUZZ)
  file(GLOB fuzz_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/*.cpp)
  foreach(src ${fuzz_srcs})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_compile_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined)
    target_link_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined)
    target_link_libraries(${name} PRIVATE sweepbench_daemon sweepbench_drivers)
  endforeach()
endif()

# The run state machine and the bench session over in-process device twins (no benchsim): every
# abort path in milliseconds (tests/support/device_twins.h).
add_library(sweepbench_twins STATIC support/device_twins.cpp)
target_include_directories(sweepbench_twins PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(sweepbench_twins PUBLIC sweepbench_daemon)
sweepbench_add_test_dir(run "sweepbench_twins" unit)

# The results index, the outbox and the fleet database (daemon/results/, docs/results.md), the
# latter against real PostgreSQL servers the tests start themselves (tests/support/pg_server.h;
# skipped, saying so, where Debian's postgresql is not installed). The CLI's history and stats
# are run as the built `sweepbench`; results_sender_probe is the daemon's results side as a
# process to kill -9.
add_library(sweepbench_pg_server STATIC support/pg_server.cpp)
target_include_directories(sweepbench_pg_server PUBLIC ${PROJECT_SOURCE_DIR})
add_executable(results_sender_probe support/results_sender_probe.cpp)
target_link_libraries(results_sender_probe PRIVATE sweepbench_results)
set_target_properties(results_sender_probe PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
# Labelled e2e (one at a time): they start servers, benchsim and sweepbenchd. The longest,
# FleetDaemonsTest.ServerStopped*, runs three benches (six processes) through the issue's
# minute-long outage: about 70 s; the whole set about 110 s on 2 cores.
sweepbench_add_test_dir(results "sweepbench_twins;sweepbench_results;sweepbench_pg_server;sweepbench_sim" e2e)
add_dependencies(test_results sweepbench sweepbenchd benchsim results_sender_probe)
# The trend page of `sweepbench stats --html` looked at in headless Chromium, as report.html is:
# the page HistoryTest.CliJsonShapesAndTheTrendPage writes (kept in trend-html/).
set(trend_html_dir ${CMAKE_CURRENT_BINARY_DIR}/trend-html)
add_test(NAME trend_html_renders_in_chromium
  COMMAND bash -c "\"$1\" --gtest_brief=1 --gtest_filter='HistoryTest.CliJsonShapesAndTheTrendPage' && \"$2\" \"$3/trend.html\" \"$3/screenshot.png\""
          bash $<TARGET_FILE:test_results> ${PROJECT_SOURCE_DIR}/scripts/check_report_html.sh
          ${trend_html_dir})
set_tests_properties(trend_html_renders_in_chromium PROPERTIES
  LABELS e2e RUN_SERIAL TRUE SKIP_RETURN_CODE 77 TIMEOUT 300
  ENVIRONMENT SWEEPBENCH_TREND_DIR=${trend_html_dir})

# daemon/'s sizes (the structure issue): no function over 80 lines, no file over 600
# (scripts/check_daemon_sizes.py, its allowlist for daemon/run/ and daemon/session/).
add_test(NAME daemon_function_and_file_sizes COMMAND python3 ${PROJECT_SOURCE_DIR}/scripts/check_daemon_sizes.py ${PROJECT_SOURCE_DIR})
set_tests_properties(daemon_function_and_file_sizes PROPERTIES LABELS unit)

# The Debian package (README "Install"): cpack -G DEB from this build, its file list, control
# fields, conffiles and maintainer scripts, installed into a scratch root (dpkg -x) with
# systemd-sysusers/-tmpfiles --root and `systemd-analyze verify --root` on the installed unit
# (scripts/package-test.sh). About 10 s once the binaries are built.
add_test(NAME package_deb COMMAND ${PROJECT_SOURCE_DIR}/scripts/package-test.sh ${PROJECT_BINARY_DIR})
set_tests_properties(package_deb PROPERTIES LABELS e2e TIMEOUT 300)

# `sweepbench plan` (daemon/plan/, docs/plan.md): its unit tests and its Monte Carlo validation.
target_link_libraries(test_daemon PRIVATE sweepbench_plan)
target_link_libraries(test_accuracy PRIVATE sweepbench_plan)
