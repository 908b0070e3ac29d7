#!/usr/bin/env bash
# vistracker_ros quick start for a fresh Debian 12 / Python 3.11 machine.
#   ./quickstart.sh demo        set up (apt packages, .venv from requirements.lock, the package, body-model cache), run `vistracker demo`
#   ./quickstart.sh test        the same set-up if needed, then the test suite (extra arguments go to pytest)
#   ./quickstart.sh test-fast   the same, without the tests marked slow (under a minute)
#   ./quickstart.sh setup       the set-up alone
#   ./quickstart.sh lock        re-resolve setup.py's requirements into requirements.lock; kept only if the suite passes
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
# The built-in detector's MediaPipe: the last release whose wheel ships its pose model. Installed
# without its declared requirements (see setup.py); those it really needs are in the lock.
MEDIAPIPE="mediapipe==0.10.14"

# .venv holds exactly the versions in requirements.lock, and the package itself (editable).
install_locked() {
  [ -x .venv/bin/python ] || "$PY" -m venv .venv
  local stamp=".venv/.vistracker-installed" want
  want="$( (cat setup.py requirements.lock; echo "$MEDIAPIPE") | sha256sum | cut -d' ' -f1)"
  if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
    .venv/bin/python -m pip install -q --upgrade pip
    # torch is pinned to the CPU build (2.13.0); install it first so nothing pulls a CUDA build.
    .venv/bin/python -m pip install -q torch==2.13.0
    .venv/bin/python -m pip install -q -r requirements.lock
    .venv/bin/python -m pip install -q --no-deps "$MEDIAPIPE"
    .venv/bin/python -m pip install -q --no-deps -e .
    echo "$want" > "$stamp"
  fi
}

# Resolves setup.py's loose requirements as of today in a scratch environment and writes them as the lock.
resolve_lock() {
  local scratch=".venv-lock"
  rm -rf "$scratch"
  "$PY" -m venv "$scratch"
  "$scratch/bin/python" -m pip install -q --upgrade pip
  "$scratch/bin/python" -m pip install -q torch==2.13.0
  "$scratch/bin/python" -m pip install -q '.[test,smpl]'
  {
    echo "# Exact versions of every Python dependency, direct and transitive, installed by ./quickstart.sh."
    echo "# Refresh: ./quickstart.sh lock (resolves setup.py's loose requirements anew, then runs the suite on them)."
    echo "# Resolved $(date +%F) on $(. /etc/os-release && echo "$PRETTY_NAME") / Python $("$scratch/bin/python" -c 'import platform; print(platform.python_version())') ($(uname -m)); torch is the CPU build 2.13.0."
    "$scratch/bin/python" - <<'PY'
# Every distribution pip installed, as name==version. Left out: the ROS packages' own
# egg-info records inside the ros-* wheels (no INSTALLER: no index serves them), pip's
# tooling, and the project; the CPU build's local label (+cpu) is dropped, since
# `torch==2.13.0` is what takes it from the local disk.
from importlib.metadata import distributions
lines = set()
for d in distributions():
    name = d.metadata["Name"]
    if d.read_text("INSTALLER") and name.lower() not in ("pip", "setuptools", "wheel", "vistracker_ros", "vistracker-ros"):
        lines.add(f"{name}=={d.version.split('+')[0] if name == 'torch' else d.version}")
print("\n".join(sorted(lines, key=str.lower)))
PY
  } > requirements.lock.new
  rm -rf "$scratch"
}

case "$job" in
  lock)
    resolve_lock
    cp requirements.lock requirements.lock.old
    mv requirements.lock.new requirements.lock
    install_locked
    .venv/bin/vistracker prepare >/dev/null
    if .venv/bin/python -m pytest -q test "$@"; then
      rm requirements.lock.old
      echo "requirements.lock refreshed; the suite passes on it (git diff requirements.lock)"
    else
      mv requirements.lock.old requirements.lock
      echo "the suite fails on the newly resolved versions: requirements.lock is left as it was" >&2
      exit 1
    fi
    exit 0 ;;
esac

install_locked
# The first Anny build takes 50-100 s and is cached (ANNY_CACHE_DIR, default ~/.cache/anny).
.venv/bin/vistracker prepare >/dev/null

case "$job" in
  demo) exec .venv/bin/vistracker demo "$@" ;;
  test) exec .venv/bin/python -m pytest -q test "$@" ;;
  test-fast) exec .venv/bin/python -m pytest -q -m "not slow" test "$@" ;;
  setup) ;;
  *) echo "usage: $0 demo|test|test-fast|setup|lock" >&2; exit 2 ;;
esac
