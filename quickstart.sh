#!/usr/bin/env bash
# vistracker_ros quick start for a fresh Debian 12 / Python 3.11 machine.
#   ./quickstart.sh demo   set up (apt packages, .venv, the package, body-model cache), run `vistracker demo`
#   ./quickstart.sh test   the same set-up if needed, then the test suite
# Idempotent: a second run only checks what is already there.
set -euo pipefail
cd "$(dirname "$0")"
job="${1:-demo}"
shift || true

APT_PACKAGES=(python3-venv libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri)
missing=()
for pkg in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if [ "${#missing[@]}" -gt 0 ]; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}"
fi

PY="${PYTHON:-python3}"
[ -x .venv/bin/python ] || "$PY" -m venv .venv
# Reinstall only when the package's dependencies change.
stamp=".venv/.vistracker-installed"
want="$(sha256sum setup.py | cut -d' ' -f1)"
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  .venv/bin/python -m pip install -q --upgrade pip
  # torch is pinned to the CPU build (2.13.0); install it first so nothing pulls a CUDA build.
  .venv/bin/python -m pip install -q torch==2.13.0
  .venv/bin/python -m pip install -q -e '.[test,smpl]'
  echo "$want" > "$stamp"
fi
# The first Anny build takes 50-100 s and is cached (ANNY_CACHE_DIR, default ~/.cache/anny).
.venv/bin/vistracker prepare >/dev/null

case "$job" in
  demo) exec .venv/bin/vistracker demo "$@" ;;
  test) exec .venv/bin/python -m pytest -q test "$@" ;;
  setup) ;;
  *) echo "usage: $0 demo|test|setup" >&2; exit 2 ;;
esac
