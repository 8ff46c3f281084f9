# Source this file (". scripts/env.sh") to get the project's venv and built workspace in a bash
# shell: the console scripts (kamanbare-cpg, ...) and the ROS packages then resolve.
_kb_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
case $- in *u*) _kb_nounset=1; set +u ;; *) _kb_nounset=0 ;; esac
# shellcheck disable=SC1091
. "${KAMANBARE_VENV:-$_kb_root/.venv}/bin/activate"
if [ -f "$_kb_root/ros2_ws/install/local_setup.bash" ]; then
  # shellcheck disable=SC1091
  . "$_kb_root/ros2_ws/install/local_setup.bash"
fi
[ "$_kb_nounset" = 1 ] && set -u
unset _kb_root _kb_nounset
