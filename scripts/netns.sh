#!/usr/bin/env bash
# Run a command in a private network namespace that has only a loopback
# interface, so ROS 2 (DDS) discovery, CAN-over-UDP and test servers can
# never send a packet off this machine.
#
#   scripts/netns.sh python -m pytest -q
#   scripts/netns.sh bash -c 'ros2-node-a & ros2-node-b; wait'
#
# All processes started inside share the namespace, so nodes in several
# processes still discover each other over loopback (multicast is enabled
# on lo for DDS discovery).
set -euo pipefail
if [ $# -eq 0 ]; then
  echo "usage: scripts/netns.sh COMMAND [ARG...]" >&2
  exit 2
fi

# Already inside a namespace this script made: nothing to do. Trust the
# flag only if the kernel agrees that lo is the only interface.
if [ "${ASSEMBLER_NETNS:-}" = 1 ]; then
  ifaces="$(ip -o link show 2>/dev/null | awk -F': ' '{print $2}' | tr '\n' ' ')"
  if [ "$ifaces" = "lo " ]; then
    exec "$@"
  fi
fi

inner='ip link set lo up 2>/dev/null || true
ip link set lo multicast on 2>/dev/null || true
export ASSEMBLER_NETNS=1
exec "$@"'

# Root (CI, this machine) can unshare directly; otherwise try an
# unprivileged user namespace, which many desktops allow.
if [ "$(id -u)" = 0 ] && unshare -n true 2>/dev/null; then
  exec unshare -n bash -c "$inner" netns.sh "$@"
elif unshare -rn true 2>/dev/null; then
  exec unshare -rn bash -c "$inner" netns.sh "$@"
fi

# Last resort (e.g. a container without CAP_SYS_ADMIN): keep ROS 2 on
# localhost by configuration only. This does NOT stop other sockets.
cat >&2 <<'WARN'
########################################################################
# scripts/netns.sh: WARNING: could not create a private network        #
# namespace (unshare -n and unshare -rn both failed). Running on the   #
# HOST network with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and        #
# ROS_LOCALHOST_ONLY=1 only. Nothing else is isolated.                 #
########################################################################
WARN
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_LOCALHOST_ONLY=1
export ASSEMBLER_NETNS=0
exec "$@"
