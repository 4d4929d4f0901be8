#!/usr/bin/env bash
# Check that the repository builds with colcon the way the rig PC builds it: both packages,
# vbi_msgs (ament_cmake, msg_schemas/) and vbi_ros (ament_python, repository root), into a
# temporary workspace (build/install/log bases are temporary; the source tree is not written).
#
#   tools/colcon_check.sh [VENV]           VENV: argument, else $VENV, else .venv
#
# Environment:
#   LAYOUT=workspace (default)  a temp workspace src/ with symlinks  src/vbi_ros -> repo  and
#                               src/vbi_msgs -> repo/msg_schemas, then a plain `colcon build`
#                               (this is the layout the rig PC must use, see below);
#   LAYOUT=repo                 `colcon build --base-paths . msg_schemas` in the repository root.
#   SYMLINK_INSTALL=1           add --symlink-install.
#   KEEP=1                      keep the temp workspace (path printed).
#
# Why not a plain `colcon build` over the repo: colcon's recursive crawl stops descending at the
# first directory that is a package, and the repository root is the vbi_ros package, so
# msg_schemas/ (vbi_msgs) is never discovered. Either name it explicitly (--base-paths), or
# link it into the workspace's src/ next to the repository.
#
# With the pip wheels (no ROS install) the venv prefix plays the role of /opt/ros/jazzy:
# AMENT_PREFIX_PATH/CMAKE_PREFIX_PATH point at it. On a real ROS install source
# /opt/ros/jazzy/setup.bash first and pass the system python's venv (or none: VENV=/usr).
set -euo pipefail

die() { echo "colcon_check: ERROR: $*" >&2; exit 1; }
log() { echo "colcon_check: $*"; }

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV_ARG="${1:-${VENV:-.venv}}"
case "$VENV_ARG" in
  /*) VENV="$VENV_ARG" ;;
  *) VENV="$REPO/$VENV_ARG" ;;
esac
PY="$VENV/bin/python"
COLCON="$VENV/bin/colcon"
LAYOUT="${LAYOUT:-workspace}"
JOBS="${JOBS:-2}"

# colcon from pip, pinned (the versions this check was verified with). Note colcon-core pulls in
# the pytest plugins pytest-cov, pytest-repeat and pytest-rerunfailures (inert unless enabled).
COLCON_WHEELS=(
  colcon-core==0.21.3
  colcon-ros==0.5.0
  colcon-cmake==0.2.30
  colcon-python-setup-py==0.2.9
  colcon-recursive-crawl==0.2.3
  colcon-package-selection==0.2.10
  colcon-output==0.2.15
)

[ -x "$PY" ] || die "no Python at $PY"
if [ ! -x "$COLCON" ]; then
  log "installing colcon into $VENV: ${COLCON_WHEELS[*]}"
  "$PY" -m pip install -q --disable-pip-version-check "${COLCON_WHEELS[@]}" \
    || die "pip install of colcon failed"
fi
"$PY" -c 'import ament_package, catkin_pkg' 2>/dev/null \
  || die "ament_package/catkin_pkg missing in $VENV: run tools/build_msgs.sh first (installs the build wheels)"

WS="$(mktemp -d "${TMPDIR:-/tmp}/vbi_colcon.XXXXXX")"
cleanup() {
  if [ "${KEEP:-0}" = 1 ]; then log "kept workspace $WS"; else rm -rf "$WS"; fi
}
trap cleanup EXIT

# The venv prefix is the underlay (what /opt/ros/jazzy is on the rig PC).
if [ -z "${ROS_DISTRO:-}" ]; then
  export AMENT_PREFIX_PATH="$VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
  export CMAKE_PREFIX_PATH="$VENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
fi
export ROS_LOG_DIR="$WS/ros_log"
export MAKEFLAGS="-j$JOBS"

discovery=()
args=(--build-base "$WS/build" --install-base "$WS/install"
      --event-handlers console_cohesion+ summary+)
[ "${SYMLINK_INSTALL:-0}" = 1 ] && args+=(--symlink-install)

case "$LAYOUT" in
  workspace)
    mkdir -p "$WS/src"
    ln -s "$REPO" "$WS/src/vbi_ros"
    ln -s "$REPO/msg_schemas" "$WS/src/vbi_msgs"
    cd "$WS"
    ;;
  repo)
    cd "$REPO"
    discovery=(--base-paths . msg_schemas)
    ;;
  *) die "LAYOUT must be workspace or repo, not '$LAYOUT'" ;;
esac

# --cmake-args takes every argument after it: keep it last.
cmd=("$COLCON" --log-base "$WS/log" build "${discovery[@]}" "${args[@]}"
     --cmake-args -DBUILD_TESTING=OFF -DPython3_EXECUTABLE="$PY")
log "${cmd[*]}  (in $PWD)"
t0=$(date +%s%N)
if ! "${cmd[@]}" >"$WS/colcon.out" 2>&1; then
  cat "$WS/colcon.out" >&2
  KEEP=1
  die "colcon build failed (workspace kept: $WS)"
fi
t1=$(date +%s%N)
grep -E '^(Starting|Finished|Failed|Summary|  )' "$WS/colcon.out" || true

for pkg in vbi_msgs vbi_ros; do
  [ -f "$WS/install/$pkg/share/$pkg/package.xml" ] \
    || { cat "$WS/colcon.out" >&2; die "colcon did not build/install $pkg"; }
done

# Smoke test of the install space: source it (as the rig does) and import both packages from
# it, serialize a message with the colcon-built type support, look both up in the ament index.
if ! (
  set +u
  # shellcheck disable=SC1091
  . "$WS/install/setup.sh"
  set -u
  cd /
  "$PY" - "$WS/install" <<'EOF'
import os, sys
install = os.path.abspath(sys.argv[1])
import vbi_msgs.msg, vbi_ros
from ament_index_python.packages import get_package_share_directory
from rclpy.serialization import deserialize_message, serialize_message
from vbi_msgs.msg import DisplacementBlock
for mod in (vbi_msgs.msg, vbi_ros):
    path = os.path.abspath(mod.__file__)  # not realpath: --symlink-install links into build/
    # with --symlink-install vbi_ros is a develop install that imports from the source tree
    assert path.startswith(install) or mod is vbi_ros, f"{mod.__name__} imported from {path}, not {install}"
for pkg in ("vbi_msgs", "vbi_ros"):
    share = os.path.abspath(get_package_share_directory(pkg))
    assert share.startswith(install), f"{pkg} share dir {share} is not in {install}"
m = DisplacementBlock(n_samples=2, channel_names=["laser_1"], positions=[0.5],
                      displacement=[1e-3, float("nan")], status=[0, DisplacementBlock.DROPOUT])
back = deserialize_message(serialize_message(m), DisplacementBlock)
assert back.status.tolist() == [0, 9] and back.displacement[0] == 1e-3
assert os.access(os.path.join(install, "vbi_ros", "lib", "vbi_ros", "vbi"), os.X_OK), "no lib/vbi_ros/vbi"
print("colcon_check: install space OK:", os.path.dirname(vbi_msgs.msg.__file__))
EOF
); then
  KEEP=1
  die "the colcon install space does not work (workspace kept: $WS)"
fi
log "OK: colcon built vbi_msgs + vbi_ros (LAYOUT=$LAYOUT) in $(( (t1 - t0) / 1000000000 )).$(( (t1 - t0) / 100000000 % 10 )) s"
