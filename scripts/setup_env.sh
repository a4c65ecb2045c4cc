# Source me (bash): creates/reuses the project virtual environment at .venv/ and installs
# the pinned dependencies from requirements-test.txt plus lsn_ros itself (editable).
# A second run only checks a stamp and changes nothing.
set -euo pipefail
LSN_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
LSN_VENV="$LSN_ROOT/.venv"
_lsn_py="$(command -v python3.11 || command -v python3 || true)"
if [ -z "$_lsn_py" ]; then
  echo "lsn_ros setup: no python3 found; install Python 3.11 (Debian: apt-get install python3)" >&2
  exit 1
fi
if [ ! -x "$LSN_VENV/bin/python" ]; then
  if ! "$_lsn_py" -m venv "$LSN_VENV" 2>/dev/null; then
    if command -v apt-get >/dev/null && [ "$(id -u)" = 0 ]; then
      apt-get update -qq && apt-get install -y -qq python3-venv >/dev/null
      rm -rf "$LSN_VENV"; "$_lsn_py" -m venv "$LSN_VENV"
    else
      echo "lsn_ros setup: '$_lsn_py -m venv' failed; install python3-venv" >&2; exit 1
    fi
  fi
fi
_lsn_stamp="$LSN_VENV/.lsn_ros_stamp"
_lsn_want="$(cat "$LSN_ROOT/requirements.txt" "$LSN_ROOT/requirements-test.txt" \
  "$LSN_ROOT/setup.py" "$LSN_ROOT/setup.cfg" | sha256sum | cut -d' ' -f1)"
if [ "$(cat "$_lsn_stamp" 2>/dev/null)" != "$_lsn_want" ]; then
  # One installer at a time: parallel shells (or CI jobs) sharing this venv wait here and
  # re-check the stamp, instead of running two pip installs into one environment.
  exec 9>"$LSN_VENV/.lsn_ros_lock"
  flock 9
fi
if [ "$(cat "$_lsn_stamp" 2>/dev/null)" != "$_lsn_want" ]; then
  echo "lsn_ros setup: installing pinned dependencies into $LSN_VENV (first run takes ~1 min)" >&2
  "$LSN_VENV/bin/python" -m pip install -q --disable-pip-version-check \
    -r "$LSN_ROOT/requirements-test.txt"
  "$LSN_VENV/bin/python" -m pip install -q --disable-pip-version-check \
    --no-deps --no-build-isolation -e "$LSN_ROOT"
  echo "$_lsn_want" > "$_lsn_stamp"
fi
exec 9>&-
# Activate, and make ament_index_python and the ROS middleware work from the venv.
export VIRTUAL_ENV="$LSN_VENV"
export PATH="$LSN_VENV/bin:$PATH"
export AMENT_PREFIX_PATH="$LSN_VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
# Every ROS process we start stays on loopback (see README "Networking").
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
set +euo pipefail
