#!/usr/bin/env bash
# Idempotent setup of the development workspace, safe to re-run (fast when nothing changed):
#   1. .venv (python3.11) with requirements.txt installed; skipped when .venv/.requirements.sha256
#      matches requirements.txt,
#   2. colcon build of injector_sim into .build/install (merged layout), run with the venv's
#      python so lib/injector_sim/* get a .venv/bin/python shebang; skipped when the sources
#      hash (scripts/source_hash.py) matches .build/install/.injector_sim_source_hash,
#   3. lib/injector_sim/warm_up: numba's cache of the install filled, once per build.
# Set INJECTOR_SIM_FORCE_BUILD=1 to rebuild anyway. Output of the build: .build/colcon_build.log.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "${ROOT}"
VENV="${ROOT}/.venv"
BUILD="${ROOT}/.build"
INSTALL="${BUILD}/install"

# The network rule holds for everything started from here (scripts/ros_env.sh).
# shellcheck source=scripts/ros_env.sh
source "${ROOT}/scripts/ros_env.sh"

say() { printf '[bootstrap] %s\n' "$*"; }

mkdir -p "${BUILD}"
touch "${BUILD}/COLCON_IGNORE"  # a `colcon build` in the repo must not crawl into .build
# One bootstrap at a time per work tree (other engineers share it).
exec {lock_fd}>"${BUILD}/bootstrap.lock"
flock "${lock_fd}" 2>/dev/null || true

# --- 0. system tools of the two-host test --------------------------------------------------------
# test/integration/test_two_hosts.py makes network namespaces (ip, iproute2) and puts loss on
# their link (nft, nftables). A fresh CI machine (root, apt) gets them here; elsewhere the test
# skips with the reason. Not fatal: nothing else needs them.
if ! command -v nft >/dev/null 2>&1 || ! command -v ip >/dev/null 2>&1; then
  if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null 2>&1; then
    say 'installing nftables and iproute2 (the two-host test) with apt-get'
    if ! { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
      nftables iproute2; } >"${BUILD}/apt_install.log" 2>&1; then
      say 'warning: apt-get install nftables iproute2 failed (.build/apt_install.log):' \
        'the two-host test will skip'
    fi
  else
    say 'note: nft or ip missing and no root apt-get: the two-host test will skip'
  fi
fi

# --- 1. virtual environment ---------------------------------------------------------------------
find_python() {
  local cand
  for cand in "${INJECTOR_SIM_PYTHON:-}" python3.11 python3; do
    [ -n "${cand}" ] || continue
    if command -v "${cand}" >/dev/null 2>&1 &&
      "${cand}" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null; then
      echo "${cand}"
      return 0
    fi
  done
  return 1
}

req_hash="$(sha256sum requirements.txt | cut -d' ' -f1)"
stamp="${VENV}/.requirements.sha256"
if [ ! -x "${VENV}/bin/python" ] || ! "${VENV}/bin/python" -c 'import sys' 2>/dev/null; then
  py="$(find_python)" || { say 'error: Python 3.11 not found (python3.11 or python3)'; exit 1; }
  say "creating ${VENV} with $(command -v "${py}")"
  rm -rf "${VENV}"
  "${py}" -m venv "${VENV}"
fi
touch "${VENV}/COLCON_IGNORE"  # the venv holds share/*/package.xml files: not ours to build
if [ "$(cat "${stamp}" 2>/dev/null || true)" != "${req_hash}" ]; then
  say 'installing requirements.txt into .venv (first run: about half a minute)'
  if ! "${VENV}/bin/python" -m pip install --disable-pip-version-check --no-input \
    -r requirements.txt >"${BUILD}/pip_install.log" 2>&1; then
    tail -n 40 "${BUILD}/pip_install.log"
    say 'error: pip install failed (see .build/pip_install.log)'
    exit 1
  fi
  echo "${req_hash}" >"${stamp}"
else
  say '.venv up to date'
fi

# --- 2. colcon build ----------------------------------------------------------------------------
src_hash="$("${VENV}/bin/python" scripts/source_hash.py)"
build_stamp="${INSTALL}/.injector_sim_source_hash"
warm_stamp="${INSTALL}/.injector_sim_warm_hash"
if [ -n "${INJECTOR_SIM_FORCE_BUILD:-}" ] || [ ! -x "${INSTALL}/lib/injector_sim/node" ] ||
  [ "$(cat "${build_stamp}" 2>/dev/null || true)" != "${src_hash}" ]; then
  say 'colcon build -> .build/install'
  rm -f "${warm_stamp}"  # the installed modules are new: their numba cache is to be refilled
  # numba keys a cached kernel by its own file's stamp only, not by the files of the functions it
  # inlines (an element, the integrator): a changed source makes every cached kernel suspect.
  find "${ROOT}/injector_sim" "${INSTALL}" -path '*/__pycache__/*' \( -name '*.nbi' -o -name '*.nbc' \) \
    -delete 2>/dev/null || true
  # PYTHONPATH from a sourced ros_env.sh would let setup.py see the old install: drop it here.
  if ! env -u PYTHONPATH -u AMENT_PREFIX_PATH "${VENV}/bin/python" -m colcon \
    --log-base "${BUILD}/log" build \
    --paths "${ROOT}" --build-base "${BUILD}/colcon" --install-base "${INSTALL}" \
    --merge-install --event-handlers console_direct+ >"${BUILD}/colcon_build.log" 2>&1; then
    cat "${BUILD}/colcon_build.log"
    say 'error: colcon build failed (log above, also in .build/colcon_build.log)'
    exit 1
  fi
  echo "${src_hash}" >"${build_stamp}"
else
  say '.build/install up to date'
fi

# colcon writes the interpreter that ran it into the shebang: it must be the venv's.
shebang="$(head -n1 "${INSTALL}/lib/injector_sim/node")"
if [ "${shebang}" != "#!${VENV}/bin/python" ]; then
  say "error: unexpected shebang in lib/injector_sim/node: ${shebang}"
  exit 1
fi
# --- 3. numba cache of the install ----------------------------------------------------------------
# The installed node loads its compiled kernels from numba's cache beside the installed modules;
# fill it once per build, so that no served process compiles (docs/performance.md, Start-up).
if [ "$(cat "${warm_stamp}" 2>/dev/null || true)" != "${src_hash}" ]; then
  say 'warm_up: compiling the model into the numba cache of the install (first build: ~30 s)'
  # shellcheck source=scripts/ros_env.sh
  source "${ROOT}/scripts/ros_env.sh"
  if ! "${INSTALL}/lib/injector_sim/warm_up" >"${BUILD}/warm_up.log" 2>&1; then
    cat "${BUILD}/warm_up.log"
    say 'error: warm_up failed (log above, also in .build/warm_up.log)'
    exit 1
  fi
  echo "${src_hash}" >"${warm_stamp}"
else
  say 'numba cache of the install up to date'
fi
say "ready: ${INSTALL}/lib/injector_sim/{node,record,ecu_demo,warm_up}"
