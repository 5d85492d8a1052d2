#!/usr/bin/env bash
# Quick start 2: set up (scripts/bootstrap.sh), lint with ruff, run the whole pytest suite in the
# project's ROS environment (installed workspace on PATH/PYTHONPATH/AMENT_PREFIX_PATH; the test
# harness test/conftest.py claims its own ROS_DOMAIN_ID). Extra arguments go to pytest, e.g.
#   bash scripts/test.sh -m 'not integration'      bash scripts/test.sh test/model -x
set -uo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "${ROOT}"
bash scripts/bootstrap.sh || exit 1
# shellcheck source=scripts/ros_env.sh
source scripts/ros_env.sh
PY="${INJECTOR_SIM_VENV}/bin/python"

echo '[test] ruff check .'
"${PY}" -m ruff check . || lint_rc=$?

echo '[test] pytest'
args=("$@")
[ ${#args[@]} -gt 0 ] || args=(test/ -q)
"${PY}" -m pytest "${args[@]}"
rc=$?
if [ "${rc}" -eq 5 ]; then
  echo '[test] error: pytest collected no tests' >&2
  exit 1
fi
if [ "${rc}" -eq 0 ] && [ "${lint_rc:-0}" -ne 0 ]; then
  echo '[test] error: ruff check failed' >&2
  exit 1
fi
exit "${rc}"
