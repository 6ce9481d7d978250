# Source me (bash): `source scripts/env.sh`. Puts the pip set-up on this
# shell's paths: the venv, the ROS 2 wheels' ament index, and ros_ws/install.
# Run scripts/setup.sh (or `make setup`) first.

_primal_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

if [[ ! -f "$_primal_root/.venv/bin/activate" ]]; then
    echo "env.sh: $_primal_root/.venv missing: run scripts/setup.sh first" >&2
    unset _primal_root
    return 1 2>/dev/null || exit 1
fi

case ":${AMENT_PREFIX_PATH:-}:" in
    *:/opt/ros/*) echo "env.sh: warning: a system ROS is sourced too; the pip set-up wants a shell without it" >&2 ;;
esac
# shellcheck disable=SC1091
source "$_primal_root/.venv/bin/activate"

# The wheels set no AMENT_PREFIX_PATH. install/setup.bash keeps what is
# already there, so the venv must be on it before sourcing, or it is dropped.
case ":${AMENT_PREFIX_PATH:-}:" in
    *":$VIRTUAL_ENV:"*) ;;
    *) export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
esac

if [[ -f "$_primal_root/ros_ws/install/setup.bash" ]]; then
    # shellcheck disable=SC1091
    source "$_primal_root/ros_ws/install/setup.bash"
else
    echo "env.sh: ros_ws/install/setup.bash missing: run scripts/setup.sh" >&2
fi

# Stay on this machine unless the user chose otherwise.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"

# Service answers must wait for a caller still being discovered (see the file).
export FASTRTPS_DEFAULT_PROFILES_FILE="${FASTRTPS_DEFAULT_PROFILES_FILE:-$_primal_root/ros_ws/src/primal_sim/config/fastdds.xml}"

unset _primal_root
