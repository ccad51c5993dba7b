#!/usr/bin/env bash
# `make kernel-test`: boot Debian's kernel in a VM that shares this machine's root file
# system (virtme-ng), load vcan, can-raw, i2c-dev and i2c-stub there and run tests/kernel
# with the project's .venv. Exit status: the suite's (124 if the VM timed out).
#
#   KERNEL_TEST_TIMEOUT  seconds for the whole VM run (default 3600)
#   KERNEL_TEST_WORK     disk images and results (default /tmp/pod-kernel-test)
#   KERNEL_TEST_KERNEL   kernel image (default: the newest /boot/vmlinuz-*)
#   KERNEL_TEST_CPUS / KERNEL_TEST_MEM   guest size (default: all host CPUs, 4G)
#   extra arguments go to pytest in the guest, e.g. kernel_test/run.sh -k can
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
here="$root/kernel_test"
vng_venv="${VNG_VENV:-$here/.vng}"
work="${KERNEL_TEST_WORK:-/tmp/pod-kernel-test}"
timeout_s="${KERNEL_TEST_TIMEOUT:-3600}"
cpus="${KERNEL_TEST_CPUS:-$(nproc)}"
mem="${KERNEL_TEST_MEM:-4G}"
py="$root/.venv/bin/python"
t_start=$(date +%s)

bash "$here/install.sh"
kernel="${KERNEL_TEST_KERNEL:-$(ls -1v /boot/vmlinuz-* 2>/dev/null | tail -n 1)}"
[ -n "$kernel" ] && [ -r "$kernel" ] || { echo "kernel-test: no kernel in /boot" >&2; exit 2; }
[ -x "$py" ] || { echo "kernel-test: no $py (make builds it)" >&2; exit 2; }

# KVM only if it really works (a /dev/kvm that opens and creates a VM); else TCG
accel=(--disable-kvm)
if [ -e /dev/kvm ] && "$py" - <<'EOF' 2>/dev/null; then accel=(); fi
import fcntl, os
fd = os.open("/dev/kvm", os.O_RDWR)
assert fcntl.ioctl(fd, 0xAE00) == 12            # KVM_GET_API_VERSION
os.close(fcntl.ioctl(fd, 0xAE01, 0))             # KVM_CREATE_VM
EOF
echo "kernel-test: $kernel, $([ ${#accel[@]} = 0 ] && echo KVM || echo 'TCG (no usable KVM)')," \
  "$cpus CPU(s), $mem"

# Bytecode for the tree (this machine may run with PYTHONDONTWRITEBYTECODE, and the guest
# sees the tree read-only): compiling every module again in the guest costs minutes.
"$py" -m compileall -q -j 0 "$root"/{hal,drivers,firmware,sim_backend,boards,tests} >/dev/null

# Read-only ext4 snapshots of the tree (with its .venv) and of the stdlib, for the guest to
# mount over the 9p originals (kernel_test/guest.sh says why). The stdlib one is cached.
mkdir -p "$work"
rm -rf "$work/out" && mkdir -p "$work/out"
image() {  # image FILE DIR: an ext4 image of DIR, sized to fit
  local mb
  mb=$(( $(du -sm "$2" | cut -f1) * 5 / 4 + 64 ))
  rm -f "$1"
  mkfs.ext4 -q -F -O ^has_journal -E root_owner=0:0 -L kernel-test -d "$2" "$1" "${mb}M"
}
stdlib="$("$py" -c 'import sysconfig; print(sysconfig.get_paths()["stdlib"])')"
stamp="$stdlib $("$py" -c 'import sys; print(sys.version)' | head -n 1)"
if [ ! -s "$work/stdlib.img" ] || [ "$(cat "$work/stdlib.stamp" 2>/dev/null)" != "$stamp" ]; then
  rm -rf "$work/stdlib"
  mkdir -p "$work/stdlib"
  tar -C "$stdlib" --exclude=./site-packages --exclude=./test -cf - . | tar -C "$work/stdlib" -xf -
  image "$work/stdlib.img" "$work/stdlib"
  rm -rf "$work/stdlib"
  echo "$stamp" > "$work/stdlib.stamp"
fi
image "$work/tree.img" "$root"
# matplotlib's font cache (hil-run's report plots), built here: minutes under TCG
mkdir -p "$work/mplconfig"
MPLCONFIGDIR="$work/mplconfig" "$py" -c "import matplotlib.font_manager" 2>/dev/null || true
t_images=$(date +%s)

qemu_opts="-drive file=$work/tree.img,if=none,id=podtree,format=raw,readonly=on"
qemu_opts+=" -device virtio-blk-pci,drive=podtree,serial=podtree"
qemu_opts+=" -drive file=$work/stdlib.img,if=none,id=podstdlib,format=raw,readonly=on"
qemu_opts+=" -device virtio-blk-pci,drive=podstdlib,serial=podstdlib"

echo "kernel-test: booting (images ready in $(( t_images - t_start )) s)"
# mitigations=off: a throwaway test guest has no secrets to guard
set +e
# stdout and stderr through one pipe: the guest's two console ports write to them at once
PATH="$vng_venv/bin:$PATH" timeout --kill-after=30 "$timeout_s" \
  vng --run "$kernel" "${accel[@]}" --cpus "$cpus" --memory "$mem" \
    --rwdir "$work/out" --append "mitigations=off" --qemu-opts="$qemu_opts" \
    --exec "bash $(printf '%q ' "$here/guest.sh" "$root" "$stdlib" "$work/out" "$@")" \
    2>&1 < /dev/null | cat
rc=${PIPESTATUS[0]}
set -e
rm -f "$work/tree.img"  # a snapshot of this run's tree: no use to the next run
echo "kernel-test: exit $rc, wall $(( $(date +%s) - t_start )) s" \
  "(images $(( t_images - t_start )) s, VM $(( $(date +%s) - t_images )) s);" \
  "results in $work/out"
exit "$rc"
