#!/usr/bin/env bash
# Runs tests on a real Linux CAN stack: boots Debian 12's own kernel (linux-image-amd64, 6.1) in
# qemu (software emulation; no KVM needed) with a busybox-static initramfs that loads the virtio,
# 9p and CAN modules, mounts this machine's root read-only over virtio-9p, chroots into it (the
# project's own build runs inside; /tmp and /run are the VM's tmpfs), creates vcan0 and runs
# the command. The command's exit status is this script's.
#
#   scripts/vm-test.sh                       the SocketCAN driver tests (build/tests/test_drivers
#                                            SocketCan*), a capture and a daemon run over
#                                            vcan0 (test_e2e CaptureOnSocketCan*,
#                                            DaemonSocketCan*)
#   scripts/vm-test.sh -- CMD ARGS...        any command inside the VM (run from the project root)
#   BUILD_DIR=...   the build to use (default build/)
#
# Installs qemu-system-x86 if missing; downloads the kernel and busybox-static packages into
# $VM_CACHE (default ~/.cache/sweepbench-vm) with apt-get download and unpacks them there, so the
# host's /boot and initramfs are never touched. Exit 77 (skipped) when qemu cannot run here.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
build=${BUILD_DIR:-$root/build}
cache=${VM_CACHE:-${HOME:-/root}/.cache/sweepbench-vm}
mkdir -p "$cache"

if ! command -v qemu-system-x86_64 >/dev/null; then
  echo "vm-test: installing qemu-system-x86"
  sudo=""
  [[ $(id -u) -ne 0 ]] && sudo="sudo"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends qemu-system-x86 >/dev/null
fi
command -v qemu-system-x86_64 >/dev/null || { echo "vm-test: SKIPPED: no qemu-system-x86_64"; exit 77; }

# The kernel package linux-image-amd64 depends on, and busybox-static, unpacked once.
kpkg=$(apt-cache depends linux-image-amd64 2>/dev/null | awk '/Depends: linux-image-/ {print $2; exit}')
[[ -n $kpkg ]] || { echo "vm-test: SKIPPED: linux-image-amd64 is not in the package lists"; exit 77; }
kdir=$cache/$kpkg
if [[ ! -d $kdir/boot ]]; then
  echo "vm-test: fetching $kpkg and busybox-static"
  rm -rf "$cache/dl" && mkdir -p "$cache/dl"
  (cd "$cache/dl" && apt-get download "$kpkg" busybox-static >/dev/null 2>&1) ||
    { echo "vm-test: SKIPPED: cannot download $kpkg"; exit 77; }
  rm -rf "$kdir.tmp" "$cache/busybox" && mkdir -p "$kdir.tmp" "$cache/busybox"
  dpkg -x "$cache"/dl/linux-image-*.deb "$kdir.tmp"
  dpkg -x "$cache"/dl/busybox-static*.deb "$cache/busybox"
  mv "$kdir.tmp" "$kdir"
  rm -rf "$cache/dl"
fi
vmlinuz=$(ls "$kdir"/boot/vmlinuz-*)
kver=${vmlinuz##*/vmlinuz-}
mods=$kdir/lib/modules/$kver/kernel

# What lies under the VM's fresh /tmp or /run but must stay visible: the project and its build.
carry=()
for p in "$root" "$(cd "$build" 2>/dev/null && pwd || echo "$build")"; do
  case $p in /tmp/* | /run/*) [[ " ${carry[*]} " == *" $p "* ]] || carry+=("$p") ;; esac
done

# The initramfs: busybox, the modules in dependency order, and /init.
work=$(mktemp -d /tmp/sweepbench-vm-XXXXXX)
trap 'rm -rf "$work"' EXIT
ird=$work/initrd
mkdir -p "$ird"/{bin,dev,proc,sys,mnt,lib/modules}
cp "$cache/busybox/bin/busybox" "$ird/bin/"
for a in sh mount insmod chroot poweroff echo cat; do ln -s busybox "$ird/bin/$a"; done
modules=(drivers/virtio/virtio_ring drivers/virtio/virtio drivers/virtio/virtio_pci_modern_dev
  drivers/virtio/virtio_pci_legacy_dev drivers/virtio/virtio_pci fs/netfs/netfs fs/fscache/fscache
  net/9p/9pnet net/9p/9pnet_virtio fs/9p/9p net/can/can net/can/can-raw
  drivers/net/can/dev/can-dev drivers/net/can/vcan)
names=()
for m in "${modules[@]}"; do
  cp "$mods/$m.ko" "$ird/lib/modules/"
  names+=("${m##*/}")
done

if [[ $# -gt 0 && $1 == -- ]]; then shift; fi
if [[ $# -eq 0 ]]; then
  # The CAN driver on vcan0, then a whole capture (benchsim sending on vcan0, the driver reading
  # it through AF_CAN) analysed against benchsim's truth.
  set -- sh -c "SWEEPBENCH_VCAN=vcan0 $build/tests/test_drivers --gtest_color=no --gtest_filter='SocketCan*' &&
    SWEEPBENCH_VCAN=vcan0 $build/tests/test_e2e --gtest_color=no --gtest_filter='CaptureOnSocketCan*:DaemonSocketCan*'"
fi
# The command runs from the project root, inside the chroot (this machine's root, read-only),
# from a script the initramfs carries into the VM's /run.
{
  echo '#!/bin/bash'
  printf 'cd %q || exit 1\n' "$root"
  printf '%q ' "$@"
  echo
  echo 'echo "vm-test: exit $?"'
} > "$ird/cmd.sh"

cat > "$ird/init" <<EOF
#!/bin/sh
mount -t proc proc /proc
mount -t sysfs sysfs /sys
mount -t devtmpfs dev /dev
for m in ${names[*]}; do insmod /lib/modules/\$m.ko || echo "vm-test: insmod \$m failed"; done
mount -t 9p -o trans=virtio,version=9p2000.L,ro,msize=512000 hostroot /mnt || echo "vm-test: 9p mount failed"
mount -t proc proc /mnt/proc
mount -t sysfs sysfs /mnt/sys
mount -t devtmpfs dev /mnt/dev
mkdir -p /mnt/dev/pts /mnt/dev/shm
mount -t devpts devpts /mnt/dev/pts
mount -t tmpfs shm /mnt/dev/shm
# The VM's own /tmp and /run (writable); the project and its build stay visible where they are
# even when they live under /tmp (a CI clone): held aside, then bound back over the tmpfs.
for p in ${carry[*]}; do mkdir -p /hold\$p && mount -o bind /mnt\$p /hold\$p; done
mount -t tmpfs tmp /mnt/tmp
mount -t tmpfs run /mnt/run
for p in ${carry[*]}; do mkdir -p /mnt\$p && mount -o bind /hold\$p /mnt\$p; done
chroot /mnt /bin/sh -c 'ip link set up lo && ip link add dev vcan0 type vcan && ip link set up vcan0' || echo "vm-test: no vcan0"
cp /cmd.sh /mnt/run/vm-test-cmd.sh
chroot /mnt /bin/bash /run/vm-test-cmd.sh
poweroff -f
EOF
chmod +x "$ird/init"
(cd "$ird" && find . | "$cache/busybox/bin/busybox" cpio -o -H newc 2>/dev/null | gzip -1 > "$work/initrd.gz")

echo "vm-test: booting $kver under qemu ($(nproc) host cores, software emulation)"
start=$(date +%s)
log=$work/console.log
# multidevs=remap: this root spans several filesystems (inode numbers must not collide).
timeout "${VM_TIMEOUT_S:-900}" qemu-system-x86_64 -m 2048 -smp 2 -nographic -no-reboot \
  -kernel "$vmlinuz" -initrd "$work/initrd.gz" -append "console=ttyS0 quiet panic=-1" \
  -fsdev local,id=hostroot,path=/,security_model=none,readonly=on,multidevs=remap \
  -device virtio-9p-pci,fsdev=hostroot,mount_tag=hostroot 2>&1 | tee "$log" | grep -v "^\s*$" |
  sed -n '/vm-test\|flood of\|kernel_dropped\|time source\|daemon run over\|\[ *\(RUN\|OK\|FAILED\|SKIPPED\|PASSED\) *\]\|Failure\|Expected\|Which\|actual/p'
rc=$(sed -n 's/.*vm-test: exit \([0-9]*\).*/\1/p' "$log" | tail -1)
echo "vm-test: wall time $(($(date +%s) - start)) s"
if [[ -z $rc ]]; then
  echo "vm-test: the VM did not report an exit status; console:"
  tail -40 "$log"
  exit 1
fi
exit "$rc"
