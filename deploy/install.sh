#!/bin/bash
# Install the pod runtime on a board: Debian 12 "bookworm" armhf (BeagleBone Black,
# SAMA5D27 SOM), Python 3.11. Run as root from a checkout of this repository:
#
#   deploy/install.sh --board sama5d27_front [--prefix /opt/pod] [--wheels DIR]
#                     [--no-apt] [--no-enable] [--dry-run]
#
# What comes from where (deploy/README.md has the reasons):
#   Debian: python3, python3-venv, python3-dev, build-essential, pkg-config (venv + the C
#           extensions pip builds: spidev, gpiod, and numpy when no wheel is at hand),
#           iproute2 (ip: CAN bring-up and the runtime's bus-off restart), can-utils,
#           i2c-tools, gpiod (diagnostics: candump, i2cdetect, gpioinfo).
#   pip (into /opt/pod/.venv): everything in pyproject.toml plus the board extra
#           (spidev, gpiod >= 2.0.2, sdnotify): bookworm's python3-numpy 1.24,
#           python3-can 4.1, python3-smbus2 0.4.2 and python3-pydantic 1.10 are older than
#           the pins, python3-libgpiod 1.6 is the incompatible v1 API, and cantools and
#           filterpy are not packaged.
# --wheels DIR installs offline from a wheelhouse (pip wheel '.[board]' -w DIR on another
# armhf machine): PyPI has no armv7 wheels for numpy, and building it on a BBB takes long.
set -euo pipefail

PREFIX=/opt/pod
BOARD=""
WHEELS=""
APT=1
ENABLE=1
DRY=0
SRC="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

usage() { sed -n '2,20p' "$0"; exit "${1:-2}"; }

while [ $# -gt 0 ]; do
    case "$1" in
        --board) BOARD="${2:?--board needs a name}"; shift 2 ;;
        --prefix) PREFIX="${2:?--prefix needs a path}"; shift 2 ;;
        --wheels) WHEELS="${2:?--wheels needs a directory}"; shift 2 ;;
        --no-apt) APT=0; shift ;;
        --no-enable) ENABLE=0; shift ;;
        --dry-run) DRY=1; shift ;;
        -h|--help) usage 0 ;;
        *) echo "install.sh: unknown option $1" >&2; usage 2 ;;
    esac
done

[ -n "$BOARD" ] || { echo "install.sh: --board NAME is required (one of: $(cd "$SRC/boards" && ls ./*.toml | sed 's#./##; s#\.toml##' | tr '\n' ' '))" >&2; exit 2; }
[ -f "$SRC/boards/$BOARD.toml" ] || { echo "install.sh: no board file boards/$BOARD.toml" >&2; exit 2; }
[ -f "$SRC/deploy/pod-$BOARD.service" ] || { echo "install.sh: no unit deploy/pod-$BOARD.service" >&2; exit 2; }

run() {
    echo "+ $*"
    if [ "$DRY" -eq 0 ]; then "$@"; fi
}

if [ "$DRY" -eq 0 ] && [ "$(id -u)" -ne 0 ]; then
    echo "install.sh: run as root (or use --dry-run)" >&2
    exit 2
fi

PY=python3
if [ "$DRY" -eq 0 ] || command -v "$PY" >/dev/null 2>&1; then
    "$PY" -c 'import sys; assert sys.version_info >= (3, 11), "Python 3.11+ needed"' || exit 2
fi

# 1. Debian packages --------------------------------------------------------------------
if [ "$APT" -eq 1 ]; then
    run apt-get update
    run apt-get install -y --no-install-recommends \
        python3 python3-venv python3-dev build-essential pkg-config \
        iproute2 can-utils i2c-tools gpiod
fi

# 2. service user and device groups ------------------------------------------------------
for g in i2c spi gpio dialout; do
    run groupadd -f --system "$g"
done
if ! id pod >/dev/null 2>&1; then
    run useradd --system --home-dir /var/lib/pod --no-create-home --shell /usr/sbin/nologin \
        --user-group pod
fi
run usermod -a -G i2c,spi,gpio,dialout pod
run install -m 0644 "$SRC/deploy/99-pod-devices.rules" /etc/udev/rules.d/99-pod-devices.rules
run udevadm control --reload-rules
run udevadm trigger --subsystem-match=i2c-dev --subsystem-match=spidev --subsystem-match=gpio

# 3. files ---------------------------------------------------------------------------------
run install -d -m 0755 "$PREFIX" "$PREFIX/boards" "$PREFIX/deploy" "$PREFIX/src"
run cp -a "$SRC/pyproject.toml" "$SRC/README.md" "$SRC/hal" "$SRC/drivers" "$SRC/firmware" \
    "$SRC/sim_backend" "$SRC/boards" "$PREFIX/src/"
run install -m 0644 "$SRC"/boards/*.toml "$PREFIX/boards/"
run install -m 0755 "$SRC/deploy/can-up.sh" "$SRC/deploy/install.sh" "$PREFIX/deploy/"
run install -m 0644 "$SRC/deploy/README.md" "$PREFIX/deploy/"

# 4. the venv --------------------------------------------------------------------------------
run "$PY" -m venv "$PREFIX/.venv"
PIP=("$PREFIX/.venv/bin/python" -m pip)
if [ -n "$WHEELS" ]; then
    run "${PIP[@]}" install --no-index --find-links "$WHEELS" "$PREFIX/src[board]"
else
    run "${PIP[@]}" install --upgrade pip wheel
    run "${PIP[@]}" install "$PREFIX/src[board]"
fi
run "$PREFIX/.venv/bin/python" -c \
    'import can, cantools, gpiod, numpy, serial, smbus2, spidev; assert hasattr(gpiod, "request_lines")'

# 5. systemd ---------------------------------------------------------------------------------
run install -m 0644 "$SRC/deploy/pod-$BOARD.service" "/etc/systemd/system/pod-$BOARD.service"
run systemctl daemon-reload
if [ "$ENABLE" -eq 1 ]; then
    run systemctl enable "pod-$BOARD.service"
fi
echo "installed pod-$BOARD.service (start: systemctl start pod-$BOARD; logs: journalctl -u pod-$BOARD)"
