# Source this file (bash or zsh) to get a working ROS-TMS shell:
#   source catkin_config/env.sh
# It activates the workspace venv, sources devel/setup.bash and sets loopback defaults for
# ROS_MASTER_URI / ROS_HOSTNAME when they are unset.
if [ -n "${BASH_SOURCE[0]:-}" ]; then _tms_cfg="${BASH_SOURCE[0]}"; else _tms_cfg="${(%):-%x}"; fi
TMS_WS="$(cd "$(dirname "$_tms_cfg")/.." && pwd)"
export TMS_WS
unset _tms_cfg
if [ ! -f "$TMS_WS/devel/setup.bash" ] || [ ! -x "$TMS_WS/.venv/bin/python" ]; then
  echo "env.sh: the workspace is not set up yet; run 'make setup' in $TMS_WS" >&2
  return 1 2>/dev/null || exit 1
fi
# shellcheck disable=SC1091
. "$TMS_WS/.venv/bin/activate"
# shellcheck disable=SC1091
. "$TMS_WS/devel/setup.bash"
export ROS_MASTER_URI="${ROS_MASTER_URI:-http://127.0.0.1:11311}"
if [ -z "${ROS_HOSTNAME:-}" ] && [ -z "${ROS_IP:-}" ]; then export ROS_HOSTNAME=127.0.0.1; fi
export TMS_BAGS_DIR="${TMS_BAGS_DIR:-$TMS_WS/bags}"
