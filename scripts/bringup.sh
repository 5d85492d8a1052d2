#!/usr/bin/env bash
# scripts/bringup.sh [--cylinders N] [--out DIR] [--duration S]: the injector bench (node, ECU
# demo, recorder) in one step from the PyPI setup, what `ros2 launch injector_sim
# injector_bench.launch.py` starts on a ROS install (both read injector_sim/ros/bringup.py).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "${ROOT}"
bash scripts/bootstrap.sh >&2
# shellcheck source=scripts/ros_env.sh
source scripts/ros_env.sh
exec "${INJECTOR_SIM_VENV}/bin/python" -m injector_sim bringup "$@"
