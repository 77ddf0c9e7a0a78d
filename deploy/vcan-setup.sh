#!/bin/sh
# Create a SocketCAN virtual bus for machines whose kernel has the vcan module (not the CI machines here:
# tests that need vcan0 skip with a reason when it is missing). Run as root.
#   deploy/vcan-setup.sh [NAME]     (default vcan0)
# Then: wamrt emulate with an arm whose [arms.can] says interface = "socketcan", channel = "vcan0" runs
# the emulated arm on it (emulator node option interface = "socketcan"), and the driver uses the same.
set -eu
name=${1:-vcan0}
modprobe vcan
ip link show "$name" >/dev/null 2>&1 || ip link add dev "$name" type vcan
ip link set "$name" mtu 16   # classic CAN only: the WAM bus has no CAN FD
ip link set up "$name"
ip -details link show "$name"
