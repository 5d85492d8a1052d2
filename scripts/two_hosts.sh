#!/usr/bin/env bash
# scripts/two_hosts.sh [ARGS...]: the bench on two hosts made of network namespaces over a lossy
# link (python -m injector_sim two-hosts ARGS; docs/multi_machine.md): the node serving 4
# injectors on one, the ECU demo and the recorder on the other, at 0, 5 and 20 % random loss.
# Needs root, iproute2 and nftables (scripts/bootstrap.sh installs them when run as root).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "${ROOT}"
bash scripts/bootstrap.sh >&2
# shellcheck source=scripts/ros_env.sh
source scripts/ros_env.sh
exec "${INJECTOR_SIM_VENV}/bin/python" -m injector_sim two-hosts "$@"
