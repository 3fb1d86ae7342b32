#!/usr/bin/env bash
# One entry point for a fresh clone: creates .venv, installs the project, then runs a job.
#   bash scripts/dev.sh demo    # the main job (see README)
#   bash scripts/dev.sh test    # the test suite
set -euo pipefail
cd "$(dirname "$0")/.."

venv=.venv
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q --upgrade pip
fi
# Re-install when pyproject.toml changed since the last install.
stamp="$venv/.installed-$(sha1sum pyproject.toml | cut -c1-12)"
if [ ! -f "$stamp" ]; then
  "$venv/bin/pip" install -q -e '.[dev]'
  touch "$stamp"
fi
# Offscreen rendering needs an OpenGL library (EGL or OSMesa); install it where we may.
if ! ldconfig -p 2>/dev/null | grep -q 'libOSMesa\.so'; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    (apt-get update -qq && apt-get install -y -qq libosmesa6 >/dev/null) || echo "warning: could not install libosmesa6; rendering may fail" >&2
  fi
fi
export MUJOCO_GL="${MUJOCO_GL:-osmesa}"
export PYOPENGL_PLATFORM="${PYOPENGL_PLATFORM:-osmesa}"

job="${1:-demo}"
shift || true
case "$job" in
  demo) exec "$venv/bin/solo-gym" demo "$@" ;;
  test) exec "$venv/bin/python" -m pytest "$@" ;;
  *) echo "usage: bash scripts/dev.sh demo|test [args...]" >&2; exit 2 ;;
esac
