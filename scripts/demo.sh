#!/usr/bin/env bash
# Quick start 1: set up (scripts/bootstrap.sh), then
#   1. an offline run of one 5 ms pulse: out/demo.png (plot) and out/demo.json (per-pulse report),
#   2. the installed node (what `ros2 run injector_sim node` starts) driven by the ECU demo for
#      DEMO_SECONDS (default 10), while scripts/echo_topics.py prints what it publishes;
#      full logs in out/demo_node.log, out/demo_driver.log and out/demo_topics.log.
set -uo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "${ROOT}"
bash scripts/bootstrap.sh || exit 1
# shellcheck source=scripts/ros_env.sh
source scripts/ros_env.sh
OUT="${ROOT}/out"
mkdir -p "${OUT}"
SECONDS_TO_RUN="${DEMO_SECONDS:-10}"
PY="${INJECTOR_SIM_VENV}/bin/python"
status=0

say() { printf '[demo] %s\n' "$*"; }

# --- 1. offline simulation ----------------------------------------------------------------------
say 'offline: one 5 ms pulse -> out/demo.png, out/demo.json'
# -P: import the installed package (PYTHONPATH), not the source tree in the current directory.
if ! "${PY}" -P -m injector_sim simulate --pulse-width 0.005 --plot "${OUT}/demo.png" --json \
  >"${OUT}/demo.json"; then
  say 'offline simulation failed (see above)'
  status=1
fi

# --- 2. node + ECU demo -------------------------------------------------------------------------
PARAMS="$("${PY}" -P -c 'from injector_sim.resources import default_params_path as p; print(p())' \
  2>/dev/null || true)"
NODE_ARGS=(--ros-args -p 'injector_names:=[inj1,inj2,inj3,inj4]')
[ -n "${PARAMS}" ] && NODE_ARGS+=(--params-file "${PARAMS}")
say "node (inj1..inj4) + ECU demo (3000 rpm, load 0.5) on ROS_DOMAIN_ID=${ROS_DOMAIN_ID} \
(localhost only) for ${SECONDS_TO_RUN} s"
"${INJECTOR_SIM_INSTALL}/lib/injector_sim/node" "${NODE_ARGS[@]}" >"${OUT}/demo_node.log" 2>&1 &
node_pid=$!

# The pulse source driving the node: the ECU demo (docs/ecu.md) with its defaults, one cylinder
# per injector of the node /injector (found from its injector_names), one injection per cylinder
# and cycle scheduled 100 ms ahead on /injector/schedule, adapting to the pulse reports.
# DRIVER=() lets the node run on its own.
DRIVER=("${INJECTOR_SIM_INSTALL}/lib/injector_sim/ecu_demo" --ros-args -p rpm:=3000.0)
driver_pid=''
if [ ${#DRIVER[@]} -gt 0 ]; then
  "${DRIVER[@]}" >"${OUT}/demo_driver.log" 2>&1 &
  driver_pid=$!
fi

"${PY}" scripts/echo_topics.py --duration "${SECONDS_TO_RUN}" --rate 1 \
  /injector/schedule /injector/inj1/current /injector/inj1/lift /injector/inj1/mass_flow \
  --require /injector/inj1/current --require /injector/schedule 2>&1 | tee "${OUT}/demo_topics.log"
[ "${PIPESTATUS[0]}" -eq 0 ] || status=1

stop() {  # stop NAME PID: SIGINT, then wait up to 10 s, then SIGKILL
  local name="$1" pid="$2" rc i
  kill -INT "${pid}" 2>/dev/null || true
  for (( i = 0; i < 100; i++ )); do
    kill -0 "${pid}" 2>/dev/null || break
    sleep 0.1
  done
  kill -KILL "${pid}" 2>/dev/null || true
  wait "${pid}"
  rc=$?
  if [ "${rc}" -ne 0 ]; then
    say "${name} exited with ${rc}; last lines of its log:"
    tail -n 5 "${OUT}/demo_${name}.log" | sed 's/^/    /'
    status=1
  fi
}
[ -n "${driver_pid}" ] && stop driver "${driver_pid}"
stop node "${node_pid}"

say 'where to look:'
say "  out/demo.png         plot of the offline 5 ms pulse"
say "  out/demo.json        its per-pulse report"
say "  out/demo_topics.log  what the node published (above)"
say "  out/demo_node.log    the node's own output"
[ -n "${driver_pid}" ] && say "  out/demo_driver.log  the ECU demo's log: target, mass error, learned dead time \
and flow, injections in time and late per cylinder every 5 s (docs/ecu.md)"
[ "${status}" -eq 0 ] && say 'done' || say 'finished with errors (see above)'
exit "${status}"
