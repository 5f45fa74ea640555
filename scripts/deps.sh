#!/usr/bin/env bash
# Installs what sweepbench needs to build and test, from Debian 12's archive (only what is
# missing, so a prepared machine pays nothing). Used by scripts/demo.sh, scripts/test.sh, .ci/run.
# chromium (and a font for it): the test that looks at report.html in a real browser
# (scripts/check_report_html.sh); without it that test is skipped.
# libsqlite3-dev, libpq-dev: the results index and the fleet database (docs/results.md);
# postgresql: the server the fleet tests start themselves (tests/support/pg_server.h), skipped
# without it.
# dpkg-dev (dpkg-shlibdeps: the .deb's dependencies), systemd (systemd-analyze, systemd-sysusers,
# systemd-tmpfiles): the package test (scripts/package-test.sh).
set -euo pipefail

packages=(
  build-essential cmake pkg-config clang libclang-rt-14-dev
  libeigen3-dev libfftw3-dev libmodbus-dev libgpiod-dev libspdlog-dev nlohmann-json3-dev
  libgtest-dev libgmock-dev libbenchmark-dev libcli11-dev libsystemd-dev
  libsqlite3-dev libpq-dev postgresql
  dpkg-dev systemd
  chromium fonts-dejavu-core
)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [[ ${#missing[@]} -gt 0 ]]; then
  echo "installing: ${missing[*]}"
  sudo=""
  [[ $(id -u) -ne 0 ]] && sudo="sudo"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi
