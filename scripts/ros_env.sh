# shellcheck shell=bash
# Source me (bash): the project's ROS environment. Every script of the project sources this file.
#
#  * Network rule: ROS 2 discovery stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST)
#    and every run gets its own ROS_DOMAIN_ID from the project range 20..59, claimed with a lock
#    file so concurrent runs on one machine never share a domain. Scripts started from a script
#    that already claimed one keep it. To talk to the node from several terminals, export the
#    same INJECTOR_SIM_ROS_DOMAIN_ID (0..101) in each before sourcing.
#  * Your own network (several machines): export INJECTOR_SIM_DISCOVERY_RANGE=SUBNET and the
#    same INJECTOR_SIM_ROS_DOMAIN_ID on every machine before sourcing (docs/multi_machine.md).
#  * DDS settings: FASTRTPS_DEFAULT_PROFILES_FILE names config/fastdds_profile.xml (socket
#    buffers) unless you named a profile of your own.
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
# One implementation: injector_sim/ros/network.py, run here as a plain script (stdlib only: this
# file is sourced before the venv exists). It prints the rule as bash; when a domain must be
# claimed it names a free lock file, this shell opens it and network.py takes the flock on that
# descriptor (--hold), so the lock belongs to this shell's open file: held until this shell and
# every child that inherited the descriptor exit. A run that took the domain in between makes
# network.py close the descriptor and name the next free one.
_injsim_network() { python3 "${INJECTOR_SIM_ROOT}/injector_sim/ros/network.py" shell --pid $$ "$@"; }
_injsim_rule="$(_injsim_network)" || { echo 'ros_env.sh: network.py failed' >&2; return 1; }
eval "${_injsim_rule}"
while [ -n "${_injsim_claim:-}" ]; do
  exec {_injsim_fd}>>"${_injsim_claim}" || return 1
  _injsim_rule="$(_injsim_network --hold "${_injsim_fd}")" || {
    echo 'ros_env.sh: network.py failed' >&2
    return 1
  }
  eval "${_injsim_rule}"  # not in a subshell: the lock fd must stay open in this shell
done
unset _injsim_rule _injsim_claim _injsim_fd
