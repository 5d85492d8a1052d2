# shellcheck shell=bash
# Source me (bash): the project's ROS environment. Every script of the project sources this file.
#
#  * Network rule: ROS 2 discovery stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST)
#    and every run gets its own ROS_DOMAIN_ID from the project range 20..59, claimed with a lock
#    file so concurrent runs on one machine never share a domain. Scripts started from a script
#    that already claimed one keep it. To talk to the node from several terminals, export the
#    same INJECTOR_SIM_ROS_DOMAIN_ID (0..101) in each before sourcing.
#  * Workspace: the colcon install in .build/install (built by scripts/bootstrap.sh) with the
#    repo's .venv as its underlay. This is what `source .build/install/local_setup.bash` would
#    set (AMENT_PREFIX_PATH, PYTHONPATH), plus the venv, which has no setup script of its own.

INJECTOR_SIM_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export INJECTOR_SIM_ROOT
export INJECTOR_SIM_VENV="${INJECTOR_SIM_ROOT}/.venv"
export INJECTOR_SIM_INSTALL="${INJECTOR_SIM_ROOT}/.build/install"

_injsim_prepend() {  # _injsim_prepend VAR VALUE: prepend VALUE to VAR unless already present
  local current="${!1:-}"
  case ":${current}:" in
    *":$2:"*) ;;
    *) export "$1=$2${current:+:${current}}" ;;
  esac
}

_injsim_site="${INJECTOR_SIM_INSTALL}/lib/python3.11/site-packages"
for _injsim_d in "${INJECTOR_SIM_INSTALL}"/lib/python3*/site-packages; do
  [ -d "${_injsim_d}" ] && _injsim_site="${_injsim_d}"
done
_injsim_prepend PATH "${INJECTOR_SIM_VENV}/bin"
_injsim_prepend AMENT_PREFIX_PATH "${INJECTOR_SIM_VENV}"
_injsim_prepend AMENT_PREFIX_PATH "${INJECTOR_SIM_INSTALL}"
_injsim_prepend PYTHONPATH "${_injsim_site}"
unset _injsim_site _injsim_d
export VIRTUAL_ENV="${INJECTOR_SIM_VENV}"

# --- network rule -------------------------------------------------------------------------------
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
unset ROS_STATIC_PEERS
unset ROS_LOCALHOST_ONLY  # deprecated switch; the discovery range above replaces it

_injsim_claim_domain() {
  local dir="${TMPDIR:-/tmp}/injector_sim_ros_domains" start=$(( $$ % 40 )) i id fd
  mkdir -p "${dir}" 2>/dev/null && chmod 1777 "${dir}" 2>/dev/null
  if command -v flock >/dev/null 2>&1; then
    for (( i = 0; i < 40; i++ )); do
      id=$(( 20 + (start + i) % 40 ))
      exec {fd}>>"${dir}/${id}.lock" || continue
      if flock -n "${fd}"; then
        _INJSIM_DOMAIN_LOCK_FD=${fd}  # held until this shell (and children holding it) exit
        _injsim_domain=${id}
        return 0
      fi
      exec {fd}>&-
    done
  fi
  _injsim_domain=$(( 20 + start ))
}

if [ -n "${INJECTOR_SIM_ROS_DOMAIN_ID:-}" ]; then
  export ROS_DOMAIN_ID="${INJECTOR_SIM_ROS_DOMAIN_ID}"
elif [ -n "${_INJECTOR_SIM_DOMAIN_OWNER:-}" ] && [ "${ROS_DOMAIN_ID:-}" = "${_INJECTOR_SIM_DOMAIN_OWNER}" ]; then
  :  # claimed by one of our own scripts up the process tree: keep it
else
  _injsim_claim_domain  # not in a subshell: the lock fd must stay open in this shell
  export ROS_DOMAIN_ID="${_injsim_domain}"
  unset _injsim_domain
  export _INJECTOR_SIM_DOMAIN_OWNER="${ROS_DOMAIN_ID}"
fi
