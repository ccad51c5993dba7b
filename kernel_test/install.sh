#!/usr/bin/env bash
# Install what `make kernel-test` needs: QEMU, a Debian kernel with its modules, virtme-ng.
# Idempotent: a second run installs nothing. Works as root, uses sudo otherwise.
#
#   qemu-system-x86   the VM (TCG software emulation where /dev/kvm is unusable)
#   linux-image-amd64 the guest kernel + modules (vcan, can-raw, i2c-stub, i2c-dev)
#   kmod, iproute2    modprobe and `ip link` inside the guest
#   busybox-static    virtme-ng builds its initramfs with it
#   virtme-ng         from the Python package index, into its own venv (kernel_test/.vng)
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
venv="${VNG_VENV:-$here/.vng}"
sudo_=""
if [ "$(id -u)" != 0 ]; then
  command -v sudo >/dev/null || { echo "kernel_test/install.sh: need root or sudo" >&2; exit 1; }
  sudo_="sudo"
fi

debs=(qemu-system-x86 linux-image-amd64 kmod iproute2 busybox-static)
missing=()
for p in "${debs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "kernel_test: apt-get install ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  $sudo_ apt-get update -q
  $sudo_ apt-get install -y -q --no-install-recommends "${missing[@]}"
fi

if ! "$venv/bin/vng" --version >/dev/null 2>&1; then
  echo "kernel_test: pip install virtme-ng into $venv"
  python3 -m venv "$venv"
  "$venv/bin/python" -m pip install -q --upgrade pip
  "$venv/bin/python" -m pip install -q virtme-ng
fi
echo "kernel_test: ready: $("$venv/bin/vng" --version 2>&1 | head -1)," \
  "kernel(s): $(ls /boot/vmlinuz-* 2>/dev/null | tr '\n' ' ')"
