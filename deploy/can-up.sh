#!/bin/sh
# Bring a SocketCAN interface up for the pod bus (deploy/README.md; the ip link commands as in
# Linux Documentation/networking/can.rst).
#
#   can-up.sh [IFACE [BITRATE [RESTART_MS]]]     defaults: can0 500000 100
#
# Classic CAN at the DBC's bitrate (bus/pod.dbc: 500 kbit/s; a BeagleBone DCAN sits
# on the bus, so no CAN FD). restart-ms makes the kernel restart the controller by itself
# after bus-off; the runtime's restart policy (hal/linux/can.py) is the second line.
# A vcan interface (development, VM tests) has no bit timing: it is only set up.
# Environment: IP (the ip binary, default "ip"), TXQUEUELEN (default 64; the kernel's
# default of 10 frames overflows with ENOBUFS on a burst of frames).
set -eu

IFACE="${1:-can0}"
BITRATE="${2:-500000}"
RESTART_MS="${3:-100}"
IP="${IP:-ip}"
TXQUEUELEN="${TXQUEUELEN:-64}"

if ! "$IP" link show dev "$IFACE" >/dev/null 2>&1; then
    echo "can-up: $IFACE: no such interface (device-tree overlay loaded? see deploy/README.md)" >&2
    exit 1
fi

"$IP" link set "$IFACE" down
if "$IP" -details link show dev "$IFACE" | grep -q "vcan"; then
    echo "can-up: $IFACE is a vcan: no bit timing"
else
    "$IP" link set "$IFACE" type can bitrate "$BITRATE" restart-ms "$RESTART_MS"
fi
"$IP" link set "$IFACE" txqueuelen "$TXQUEUELEN"
"$IP" link set "$IFACE" up
echo "can-up: $IFACE up at $BITRATE bit/s (restart-ms $RESTART_MS)"
