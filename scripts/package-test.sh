#!/usr/bin/env bash
# The Debian package, built and checked (README "Install"; ctest `package_deb`):
#   scripts/package-test.sh [BUILD_DIR]
# Builds the package in BUILD_DIR (default build-pkg/, configured here without tests if it does
# not exist) as the README says, `cmake --build BUILD_DIR --target deb` (sweepbenchd, sweepbench,
# benchsim, then cpack -G DEB into BUILD_DIR/packages/), then checks:
#   - the file list (dpkg-deb -c) is exactly the expected paths, with the expected modes;
#   - the control fields, the dependencies (dpkg-shlibdeps'), the conffiles (every file under
#     /etc/sweepbench, nothing else) and the maintainer scripts (sh -n; postinst configure,
#     prerm remove and upgrade, postrm upgrade run against stubs of systemctl, systemd-sysusers,
#     systemd-tmpfiles and udevadm that log their arguments: postinst applies the installed
#     snippets and enables and starts nothing, prerm remove disables the unit);
#   - installed into a scratch root (dpkg -x): the unit's paths (ExecStart binary, config path,
#     Documentation, user, groups, state and runtime directories, the CLI's default socket) agree
#     with the installed files; systemd-sysusers --root and systemd-tmpfiles --root apply the
#     snippets there; a shipped bench config copied to /etc/sweepbench/bench.json finds its
#     layout and register map files;
#   - systemd-analyze verify on the installed unit, with no warning.
# Exits non-zero on the first failure, naming it.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
build=${1:-$root/build-pkg}
fail() {
  echo "package-test: FAIL: $*" >&2
  exit 1
}
for tool in cmake cpack dpkg-deb dpkg-shlibdeps systemd-analyze systemd-sysusers systemd-tmpfiles \
  python3; do
  command -v "$tool" >/dev/null || fail "$tool is not installed (scripts/deps.sh installs it)"
done

if [[ ! -f $build/CMakeCache.txt ]]; then
  TARGETS="sweepbenchd sweepbench benchsim" BUILD_DIR=$build "$root/scripts/build.sh" \
    -DSWEEPBENCH_BENCHMARKS=OFF -DBUILD_TESTING=OFF
fi
build=$(cd "$build" && pwd)

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
# The README's command: the three binaries, then cpack -G DEB into BUILD_DIR/packages/.
rm -f "$build"/packages/sweepbench_*.deb
cmake --build "$build" --target deb -j"$(nproc)" >"$tmp/cpack.log" 2>&1 ||
  {
    cat "$tmp/cpack.log" >&2
    fail "cmake --build $build --target deb"
  }
debs=("$build"/packages/sweepbench_*.deb)
[[ ${#debs[@]} -eq 1 && -f ${debs[0]} ]] || fail "no single sweepbench_*.deb in $build/packages"
deb=$tmp/${debs[0]##*/}
cp "${debs[0]}" "$deb"
echo "package-test: built $(basename "$deb") ($(stat -c %s "$deb") bytes)"

# --- the file list: exactly these regular files, binaries 0755, the rest 0644, all root:root.
{
  for b in sweepbenchd sweepbench benchsim; do echo "-rwxr-xr-x root/root ./usr/bin/$b"; done
  echo "-rw-r--r-- root/root ./lib/systemd/system/sweepbenchd.service"
  echo "-rw-r--r-- root/root ./usr/lib/sysusers.d/sweepbench.conf"
  echo "-rw-r--r-- root/root ./usr/lib/tmpfiles.d/sweepbench.conf"
  echo "-rw-r--r-- root/root ./lib/udev/rules.d/60-sweepbench.rules"
  echo "-rw-r--r-- root/root ./usr/share/doc/sweepbench/README.md"
  for f in "$root"/docs/*.md; do echo "-rw-r--r-- root/root ./usr/share/doc/sweepbench/${f##*/}"; done
  (cd "$root/config" && find . -type f | sed 's|^\./||') |
    while read -r f; do echo "-rw-r--r-- root/root ./etc/sweepbench/config/$f"; done
} | sort >"$tmp/expected-files"
dpkg-deb -c "$deb" | awk '$1 !~ /^d/ {print $1, $2, $6}' | sort >"$tmp/actual-files"
diff -u "$tmp/expected-files" "$tmp/actual-files" >&2 || fail "file list (dpkg-deb -c) differs (- expected, + actual)"
echo "package-test: file list: $(wc -l <"$tmp/actual-files") files as expected"

# --- control: fields, dependencies, conffiles, maintainer scripts.
dpkg-deb -e "$deb" "$tmp/control"
field() { dpkg-deb -f "$deb" "$1"; }
[[ $(field Package) == sweepbench ]] || fail "Package: $(field Package)"
[[ $(field Architecture) == "$(dpkg --print-architecture)" ]] || fail "Architecture: $(field Architecture)"
depends=$(field Depends)
for lib in libc6 libstdc++6 libsystemd0 libmodbus5 libgpiod2 libspdlog libsqlite3-0 libpq5; do
  [[ $depends == *"$lib"* ]] || fail "Depends lacks $lib: $depends"
done
awk '{print $3}' "$tmp/actual-files" | grep '^\./etc/' | sed 's|^\.||' | sort >"$tmp/expected-conffiles"
sort "$tmp/control/conffiles" >"$tmp/actual-conffiles"
diff -u "$tmp/expected-conffiles" "$tmp/actual-conffiles" >&2 ||
  fail "conffiles differ from the files under /etc (- expected, + actual)"
for s in postinst prerm postrm; do
  [[ -x $tmp/control/$s ]] || fail "$s missing or not executable"
  sh -n "$tmp/control/$s" || fail "$s: sh -n"
done
# postinst configure / prerm remove against stubs that log their arguments.
mkdir -p "$tmp/stubs"
for t in systemctl systemd-sysusers systemd-tmpfiles udevadm deb-systemd-helper deb-systemd-invoke; do
  printf '#!/bin/sh\necho "%s $*" >>"%s"\n' "$t" "$tmp/calls" >"$tmp/stubs/$t"
  chmod +x "$tmp/stubs/$t"
done
PATH="$tmp/stubs:$PATH" sh "$tmp/control/postinst" configure "" || fail "postinst configure"
grep -qx 'systemd-sysusers /usr/lib/sysusers.d/sweepbench.conf' "$tmp/calls" ||
  fail "postinst did not run systemd-sysusers on the installed snippet: $(cat "$tmp/calls")"
grep -qx 'systemd-tmpfiles --create /usr/lib/tmpfiles.d/sweepbench.conf' "$tmp/calls" ||
  fail "postinst did not run systemd-tmpfiles --create on the installed snippet: $(cat "$tmp/calls")"
if grep -E 'enable|start|restart|deb-systemd' "$tmp/calls"; then fail "postinst enables or starts something"; fi
: >"$tmp/calls"
PATH="$tmp/stubs:$PATH" sh "$tmp/control/prerm" remove || fail "prerm remove"
PATH="$tmp/stubs:$PATH" sh "$tmp/control/prerm" upgrade 0.1.0 || fail "prerm upgrade"
PATH="$tmp/stubs:$PATH" sh "$tmp/control/postrm" upgrade 0.1.0 || fail "postrm upgrade"
grep -qx 'systemctl disable sweepbenchd.service' "$tmp/calls" || fail "prerm remove did not disable the unit"
if grep -E 'start' "$tmp/calls"; then fail "prerm/postrm start something"; fi
echo "package-test: control: Depends: $depends"
echo "package-test: conffiles: $(wc -l <"$tmp/actual-conffiles"), maintainer scripts as expected"

# --- the scratch root.
sr=$tmp/root
mkdir -p "$sr"
dpkg -x "$deb" "$sr"
unit=$sr/lib/systemd/system/sweepbenchd.service
key() { sed -n "s/^$1=//p" "$unit"; }
exec_start=$(sed -n '/^ExecStart=/,/[^\\]$/p' "$unit" | sed 's/\\$//' | tr -s ' \n' ' ' | sed 's/^ExecStart=//')
read -r -a argv <<<"$exec_start"
[[ ${argv[0]} == /usr/bin/sweepbenchd && -x $sr${argv[0]} ]] || fail "ExecStart binary ${argv[0]} not installed"
opt() {
  local i
  for ((i = 1; i < ${#argv[@]} - 1; i++)); do [[ ${argv[i]} == "$1" ]] && echo "${argv[i + 1]}"; done
}
[[ $(opt --bench) == /etc/sweepbench/bench.json ]] || fail "ExecStart --bench $(opt --bench)"
[[ $(opt --socket) == /run/sweepbench/sweepbenchd.sock ]] || fail "ExecStart --socket $(opt --socket)"
[[ $(key RuntimeDirectory) == sweepbench ]] || fail "RuntimeDirectory=$(key RuntimeDirectory) (the socket is in /run/sweepbench)"
grep -qa '/run/sweepbench/sweepbenchd.sock' "$sr/usr/bin/sweepbench" ||
  fail "the CLI's default socket is not the unit's /run/sweepbench/sweepbenchd.sock"
doc=$(key Documentation)
[[ $doc == file:* && -f $sr${doc#file:} ]] || fail "Documentation=$doc not installed"
sysusers=$sr/usr/lib/sysusers.d/sweepbench.conf
[[ $(key User) == sweepbench && $(key Group) == sweepbench ]] || fail "User/Group"
grep -qE '^u sweepbench -:sweepbench .* /var/lib/sweepbench$' "$sysusers" || fail "sysusers: no user sweepbench"
[[ $(opt --socket-group) == sweepbench ]] || fail "ExecStart --socket-group $(opt --socket-group)"
for g in $(key SupplementaryGroups); do
  # dialout is Debian's own (base-passwd); the others the snippet's.
  grep -qE "^g $g " "$sysusers" || grep -q "^$g:" /usr/share/base-passwd/group.master ||
    fail "SupplementaryGroups=$g: neither in the sysusers snippet nor a Debian base group"
done
[[ $(key StateDirectory) == sweepbench ]] || fail "StateDirectory=$(key StateDirectory)"
[[ $(key ReadWritePaths) == /var/lib/sweepbench ]] || fail "ReadWritePaths=$(key ReadWritePaths)"
grep -qE '^d /var/lib/sweepbench 0750 sweepbench sweepbench' "$sr/usr/lib/tmpfiles.d/sweepbench.conf" ||
  fail "tmpfiles: no /var/lib/sweepbench for sweepbench"
systemd-sysusers --root="$sr" >"$tmp/sysusers.log" 2>&1 || fail "systemd-sysusers --root: $(cat "$tmp/sysusers.log")"
for g in sweepbench gpio iio; do grep -q "^$g:" "$sr/etc/group" || fail "sysusers made no group $g"; done
grep -q '^sweepbench:.*:/var/lib/sweepbench:' "$sr/etc/passwd" || fail "sysusers made no user sweepbench"
systemd-tmpfiles --root="$sr" --create >"$tmp/tmpfiles.log" 2>&1 || fail "systemd-tmpfiles --root: $(cat "$tmp/tmpfiles.log")"
uid=$(awk -F: '$1 == "sweepbench" {print $3}' "$sr/etc/passwd")
[[ $(stat -c '%u %a' "$sr/var/lib/sweepbench/runs") == "$uid 750" ]] || fail "tmpfiles: /var/lib/sweepbench/runs"
# A shipped bench config as the unit's /etc/sweepbench/bench.json: its relative files resolve from
# /etc/sweepbench (the daemon resolves them from the bench config's folder).
for bench in "$sr"/etc/sweepbench/config/benches/*.json; do
  python3 - "$bench" "$sr/etc/sweepbench" <<'EOF' || fail "$(basename "$bench") as /etc/sweepbench/bench.json"
import json, os, sys
bench, base = sys.argv[1], sys.argv[2]
j = json.load(open(bench))
imus = j["imus"] if "imus" in j else [j["imu"]]
files = [i.get("layout") for i in imus] + [j.get("table", {}).get("register_map")]
for f in filter(None, files):
    p = f if os.path.isabs(f) else os.path.join(base, f)
    if not os.path.isfile(p):
        sys.exit(f"{f}: not found from /etc/sweepbench")
EOF
done
echo "package-test: scratch root: unit paths, user, groups and directories consistent"

# systemd-analyze verify (Debian 12: systemd 252). `verify --root=DIR` finds the unit and checks
# ExecStart= inside DIR (so /usr/bin/sweepbenchd need not exist on this machine), but it also
# loads the unit's dependencies (sysinit.target, network-online.target, ...) from DIR: the host's
# system units are copied to DIR/usr/lib/systemd/system (ours is in DIR/lib/systemd/system; the
# host's /lib is /usr/lib, the package's is not). Plain `verify FILE` would check ExecStart= on
# the host and fail ("Command /usr/bin/sweepbenchd is not executable"). verify exits 0 on unknown
# keys (a warning only): any output fails here.
mkdir -p "$sr/usr/lib/systemd/system"
cp -a /usr/lib/systemd/system/. "$sr/usr/lib/systemd/system/"
rm -f "$sr/usr/lib/systemd/system/sweepbenchd.service"
if ! systemd-analyze verify --root="$sr" /lib/systemd/system/sweepbenchd.service >"$tmp/verify.log" 2>&1 ||
  [[ -s $tmp/verify.log ]]; then
  cat "$tmp/verify.log" >&2
  fail "systemd-analyze verify --root on the installed unit"
fi
echo "package-test: systemd-analyze verify: clean"
echo "package-test: PASS"
