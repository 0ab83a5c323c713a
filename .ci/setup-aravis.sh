#!/usr/bin/env bash
# Aravis (GenICam cameras) for devices/camera_aravis.py and its test against the fake GigE camera.
# Idempotent, and never fails the set-up: where something cannot be done it says why and stops;
# the Aravis tests then skip with that reason.
#   1. Debian packages: gir1.2-aravis-0.8 (library + introspection), aravis-tools (arv-fake-gv-camera-0.8),
#      aravis-tools-cli (arv-tool-0.8), python3-gi (PyGObject) -- via apt-get, as root or with sudo.
#   2. PyGObject in the venv: the venv's Python is not Debian's, so PyGObject is not on its path. Debian's
#      `gi` is linked into the venv (a .pth file naming a folder that holds only a symlink to it) when both
#      Pythons share the extension ABI (same EXT_SUFFIX, e.g. .cpython-311-x86_64-linux-gnu.so).
set -uo pipefail
cd "$(dirname "$0")/.."
PY=".venv/bin/python"
say() { echo "setup-aravis: $*"; }
ready() {
  command -v arv-fake-gv-camera-0.8 >/dev/null 2>&1 &&
    "$PY" -c 'import gi; gi.require_version("Aravis", "0.8"); from gi.repository import Aravis' >/dev/null 2>&1
}
[ -x "$PY" ] || { say "skipped: no .venv yet (run uv sync first)"; exit 0; }
if ready; then exit 0; fi

need=()
for p in gir1.2-aravis-0.8 aravis-tools aravis-tools-cli python3-gi; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || need+=("$p")
done
if [ ${#need[@]} -gt 0 ]; then
  if ! command -v apt-get >/dev/null 2>&1; then
    say "skipped: apt-get not found (not Debian/Ubuntu); install Aravis 0.8 with its GObject introspection"
    say "         data, arv-fake-gv-camera-0.8 and PyGObject by hand to run the camera tests"
    exit 0
  fi
  if [ "$(id -u)" = 0 ]; then SUDO=""; elif sudo -n true 2>/dev/null; then SUDO="sudo -n"; else
    say "skipped: installing ${need[*]} needs root (no password-less sudo); run: sudo apt-get install ${need[*]}"
    exit 0
  fi
  say "installing ${need[*]}"
  if ! DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q "${need[@]}" >/dev/null 2>&1; then
    $SUDO apt-get update -q >/dev/null 2>&1
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q "${need[@]}" >/dev/null 2>&1 ||
      { say "skipped: apt-get install ${need[*]} failed (no network or no such packages here)"; exit 0; }
  fi
fi

SYS_GI=$(/usr/bin/python3 -c 'import gi, os; print(os.path.dirname(gi.__file__))' 2>/dev/null) ||
  { say "skipped: Debian's python3 cannot import gi (python3-gi missing?)"; exit 0; }
SYS_EXT=$(/usr/bin/python3 -c 'import sysconfig; print(sysconfig.get_config_var("EXT_SUFFIX"))')
VENV_EXT=$("$PY" -c 'import sysconfig; print(sysconfig.get_config_var("EXT_SUFFIX"))')
if [ "$SYS_EXT" != "$VENV_EXT" ]; then
  say "skipped: Debian's PyGObject is built for $SYS_EXT, the venv's Python needs $VENV_EXT;"
  say "         install PyGObject from PyPI instead (needs libgirepository1.0-dev libcairo2-dev pkg-config)"
  exit 0
fi
SITE=$("$PY" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
mkdir -p .venv/debian-gi
ln -sfn "$SYS_GI" .venv/debian-gi/gi
echo "$(pwd)/.venv/debian-gi" > "$SITE/debian_gi.pth"
if ready; then say "ready (PyGObject from $SYS_GI, Aravis 0.8)"; else
  say "linked $SYS_GI into the venv, but Aravis still does not import; the camera tests will skip"; fi
exit 0
