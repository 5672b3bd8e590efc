#!/bin/sh
# Bring a CAN link up from a shell (as root), without systemd-networkd.
#   bring-up.sh            vcan0, a virtual bus for `irb6-hil sim-peer`
#   bring-up.sh vcan1      another virtual bus
#   bring-up.sh can0 [bitrate]   a real adapter, 1000000 bit/s unless given
set -eu
dev=${1:-vcan0}
bitrate=${2:-1000000}
case "$dev" in
vcan*)
    modprobe vcan 2>/dev/null || true
    ip link show "$dev" >/dev/null 2>&1 || ip link add dev "$dev" type vcan
    ip link set up "$dev"
    ;;
*)
    modprobe can_raw 2>/dev/null || true
    ip link set "$dev" down 2>/dev/null || true
    # restart-ms: automatic restart after bus-off (the daemon's fault stays latched regardless)
    ip link set "$dev" type can bitrate "$bitrate" restart-ms 100
    ip link set "$dev" txqueuelen 128
    ip link set up "$dev"
    ;;
esac
ip -details link show "$dev"
