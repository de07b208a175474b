# shellcheck shell=bash
# Workspace environment for truss-fuzzy-fl.  Source it (from any cwd):
#
#     source /path/to/repo/scripts/env.sh
#
# - activates the repo's .venv (created by scripts/setup), which is the ROS 2
#   Jazzy underlay (ros-* PyPI wheels): its prefix goes on AMENT_PREFIX_PATH,
#   CMAKE_PREFIX_PATH and LD_LIBRARY_PATH;
# - sources install/setup.bash (the colcon overlay) if it exists;
# - sets safe ROS defaults (localhost-only discovery, non-zero domain) and the
#   project's Fast DDS profile (config/fastdds_profiles.xml: writers' heartbeat
#   every 50 ms, so acknowledgment waits end in time; participants' lease 4 s, so a
#   killed process stops holding back its peers after 4 s).
#   Any of ROS_AUTOMATIC_DISCOVERY_RANGE, ROS_DOMAIN_ID, RMW_IMPLEMENTATION,
#   ROS_LOG_DIR, FASTRTPS_DEFAULT_PROFILES_FILE set before sourcing is kept.
#
# Safe for callers running with `set -euo pipefail`.  Set
# TRUSS_ENV_SKIP_OVERLAY=1 to skip install/setup.bash (scripts/setup does).

_tffl_main() {
    local src root venv d
    src="${BASH_SOURCE[0]}"
    root="$(cd "$(dirname "$src")/.." && pwd -P)" || return 1
    venv="$root/.venv"
    if [ ! -x "$venv/bin/python" ]; then
        echo "env.sh: $venv not found; run $root/scripts/setup first" >&2
        return 1
    fi
    export TRUSS_FUZZY_FL_ROOT="$root"

    # Prepend $2 to the colon-separated variable named $1 unless it is already
    # there (an existing entry keeps its place, so re-sourcing does not push
    # the underlay in front of the overlay).
    _tffl_prepend() {
        local var="$1" dir="$2" cur
        cur="${!var-}"
        case ":$cur:" in
            *":$dir:"*) ;;
            *) printf -v "$var" '%s' "$dir${cur:+:$cur}" ;;
        esac
        export "${var?}"
    }

    # --- venv (python, colcon, ros wheels) -------------------------------
    # bin/activate is not guaranteed `set -u` clean; do it by hand. $venv/bin goes to the
    # front of PATH even when it is there already, so `python` is the project's whatever
    # other environment put itself before it.
    if [ "${VIRTUAL_ENV-}" != "$venv" ]; then
        if declare -F deactivate >/dev/null 2>&1; then deactivate nondestructive || true; fi
        export VIRTUAL_ENV="$venv"
        unset PYTHONHOME
    fi
    local rest=":${PATH-}:"
    while case "$rest" in *":$venv/bin:"*) true ;; *) false ;; esac; do
        rest="${rest/":$venv/bin:"/:}"
    done
    rest="${rest#:}"
    rest="${rest%:}"
    export PATH="$venv/bin${rest:+:$rest}"
    hash -r 2>/dev/null || true

    # --- ROS underlay = venv prefix ------------------------------------
    _tffl_prepend AMENT_PREFIX_PATH "$venv"
    _tffl_prepend CMAKE_PREFIX_PATH "$venv"
    # The wheels' shared libraries live in <venv>/lib plus auditwheel's
    # site-packages/ros_*.libs.  ros_wheels_bootstrapper (a .pth hook) would
    # otherwise re-exec every python process to add exactly these; we set
    # them up front (also needed by non-python binaries and the linker) and
    # mark the bootstrap as done.
    for d in "$venv"/lib/python3.*/site-packages/ros_*.libs; do
        if [ -d "$d" ]; then _tffl_prepend LD_LIBRARY_PATH "$d"; fi
    done
    _tffl_prepend LD_LIBRARY_PATH "$venv/lib"
    export _ROS_WHEELS_BOOTSTRAP_COMPLETE=1

    export ROS_VERSION="${ROS_VERSION:-2}"
    export ROS_DISTRO="${ROS_DISTRO:-jazzy}"
    export ROS_PYTHON_VERSION="${ROS_PYTHON_VERSION:-3}"

    # --- colcon overlay ---------------------------------------------------
    if [ -z "${TRUSS_ENV_SKIP_OVERLAY-}" ] && [ -f "$root/install/setup.bash" ]; then
        # colcon's generated scripts reference unset variables and may return
        # non-zero internally: relax -e/-u while sourcing, then restore.
        local had_u=0 had_e=0
        case "$-" in *u*) had_u=1 ;; esac
        case "$-" in *e*) had_e=1 ;; esac
        set +eu
        # shellcheck disable=SC1091
        . "$root/install/setup.bash"
        local rc=$?
        if [ "$had_e" = 1 ]; then set -e; fi
        if [ "$had_u" = 1 ]; then set -u; fi
        if [ "$rc" != 0 ]; then
            echo "env.sh: sourcing $root/install/setup.bash failed ($rc)" >&2
            return 1
        fi
    fi

    # --- ROS runtime defaults (user overrides win) -------------------------
    export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
    export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
    export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-77}"
    export ROS_LOG_DIR="${ROS_LOG_DIR:-$root/log/ros}"
    local profiles="$root/config/fastdds_profiles.xml"
    export FASTRTPS_DEFAULT_PROFILES_FILE="${FASTRTPS_DEFAULT_PROFILES_FILE:-$profiles}"
    unset -f _tffl_prepend
    return 0
}

_tffl_main
_tffl_rc=$?
unset -f _tffl_main
if [ "$_tffl_rc" != 0 ]; then
    unset _tffl_rc
    return 1 2>/dev/null || exit 1
fi
unset _tffl_rc
