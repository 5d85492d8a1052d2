#!/usr/bin/env bash
# scripts/run.sh EXECUTABLE [ARGS...]: what `ros2 run injector_sim EXECUTABLE [ARGS...]` would
# start (PyPI has no ros2cli): .build/install/lib/injector_sim/EXECUTABLE in the project's ROS
# environment (scripts/ros_env.sh). Example:
#   bash scripts/run.sh node --ros-args --params-file config/valtek_type30.yaml
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [ $# -lt 1 ]; then
  echo "usage: $0 EXECUTABLE [ARGS...]  (one of: $(ls "${ROOT}/.build/install/lib/injector_sim" \
    2>/dev/null | tr '\n' ' '))" >&2
  exit 2
fi
exe="$1"
shift
if [ ! -x "${ROOT}/.build/install/lib/injector_sim/${exe}" ]; then
  bash "${ROOT}/scripts/bootstrap.sh" >&2
fi
# shellcheck source=scripts/ros_env.sh
source "${ROOT}/scripts/ros_env.sh"
exec "${INJECTOR_SIM_INSTALL}/lib/injector_sim/${exe}" "$@"
