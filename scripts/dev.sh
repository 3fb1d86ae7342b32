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
# The native backend compiles C++ (scikit-build-core brings cmake and ninja as wheels when the
# machine has none): install g++ where missing. SOLO_GYM_NATIVE=0 installs without the extension.
if [ "${SOLO_GYM_NATIVE:-1}" != 0 ] && ! command -v g++ >/dev/null; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    (apt-get update -qq && apt-get install -y -qq g++ >/dev/null) \
      || echo "warning: could not install g++; the native backend will not build (SOLO_GYM_NATIVE=0 skips it)" >&2
  else
    echo "warning: g++ not found (Debian: apt-get install g++); SOLO_GYM_NATIVE=0 installs without the native backend" >&2
  fi
fi
# Re-install when the project's build inputs changed since the last install.
stamp="$venv/.installed-$(cat pyproject.toml constraints.txt CMakeLists.txt \
  $(find controllers/native/src solo_gym/native/src -type f | sort) | sha1sum | cut -c1-12)"
# The build's own requirements go into the venv and the build runs there (--no-build-isolation),
# so the build tree build/ stays valid and a rebuild compiles only what changed; where that fails,
# pip's isolated build (a full compile).
install() { "$venv/bin/pip" install -q -c constraints.txt "$@" -e '.[dev,viz,ray,rl]'; }
if [ ! -f "$stamp" ]; then
  build_requires=$("$venv/bin/python" -c 'import tomllib
print(" ".join(tomllib.load(open("pyproject.toml", "rb"))["build-system"]["requires"]))' 2>/dev/null || true)
  if [ -n "$build_requires" ] && "$venv/bin/pip" install -q -c constraints.txt $build_requires \
      && install --no-build-isolation; then
    :
  else
    echo "note: installing with an isolated build (the native extension compiles from scratch)" >&2
    install
  fi
  touch "$stamp"
fi
# Offscreen rendering (MuJoCo's EGL backend, chosen by solo_gym when there is no display)
# needs Mesa's EGL; install it where we may.
if ! ldconfig -p 2>/dev/null | grep -q 'libEGL_mesa\.so'; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    (apt-get update -qq && apt-get install -y -qq libegl1 libegl-mesa0 libgl1-mesa-dri >/dev/null) \
      || echo "warning: could not install Mesa EGL; offscreen rendering may fail" >&2
  else
    echo "warning: Mesa EGL not found (Debian: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri)" >&2
  fi
fi

job="${1:-demo}"
shift || true
case "$job" in
  demo) exec "$venv/bin/solo-gym" demo "$@" ;;
  test) exec "$venv/bin/python" -m pytest "$@" ;;
  *) echo "usage: bash scripts/dev.sh demo|test [args...]" >&2; exit 2 ;;
esac
