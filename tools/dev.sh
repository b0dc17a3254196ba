#!/usr/bin/env bash
# ttbtf developer entry point. Works on a fresh machine.
#   bash tools/dev.sh run [--headless]   set up, then open the desktop app on the built-in
#                                         material (or, with no display, print a TT-vs-Tucker result)
#   bash tools/dev.sh test [PYTEST ARGS] set up (system packages included), then run the tests
#   bash tools/dev.sh setup              only set up
# The virtual environment is .venv beside this folder (override with TTBTF_VENV).
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${TTBTF_VENV:-.venv}
PY=${PYTHON:-python3}

# Debian packages Qt's xcb platform needs under Xvfb (Mesa GL/EGL is assumed present).
SYSTEM_PACKAGES=(xvfb xauth libxcb-cursor0 libxkbcommon-x11-0 libxcb-icccm4 libxcb-keysyms1
                 libxcb-image0 libxcb-render-util0 libxcb-xinerama0 libxcb-shape0 libgl1 libegl1)

say() { printf 'ttbtf: %s\n' "$*" >&2; }

system_packages() {
    local missing=()
    if ! command -v dpkg >/dev/null 2>&1; then
        say "not a Debian-like system: make sure Xvfb and Qt's xcb libraries are installed"
        return 0
    fi
    for p in "${SYSTEM_PACKAGES[@]}"; do
        dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
    done
    [ ${#missing[@]} -eq 0 ] && return 0
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
        say "installing system packages: ${missing[*]}"
        apt-get update -qq >/dev/null
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
    else
        say "missing system packages: ${missing[*]}"
        say "install them with: sudo apt-get install ${missing[*]}"
        return 1
    fi
}

python_env() {
    if ! "$PY" -c 'import sys; sys.exit(sys.version_info < (3, 10))' 2>/dev/null; then
        say "Python >= 3.10 is needed (found: $("$PY" --version 2>&1 || echo none))"
        exit 1
    fi
    if [ ! -x "$VENV/bin/python" ]; then
        say "creating virtual environment $VENV"
        "$PY" -m venv "$VENV"
    fi
    local log="$VENV/pip-install.log"
    say "installing ttbtf and its dependencies into $VENV (log: $log)"
    if ! { "$VENV/bin/python" -m pip install -q --upgrade pip &&
           "$VENV/bin/python" -m pip install -q -e ".[test]"; } >"$log" 2>&1; then
        tail -n 30 "$log" >&2
        say "pip failed (full log: $log)"
        exit 1
    fi
}

cmd=${1:-run}
shift || true
case "$cmd" in
    setup)
        system_packages
        python_env
        ;;
    test)
        system_packages
        python_env
        # the tests use small arrays, where OpenBLAS threads only spin (and fight over 2 cores)
        export OPENBLAS_NUM_THREADS=${OPENBLAS_NUM_THREADS:-1}
        exec "$VENV/bin/python" -m pytest "$@"
        ;;
    run)
        python_env
        if [ "${1:-}" = "--headless" ] || { [ -z "${DISPLAY:-}" ] && [ -z "${WAYLAND_DISPLAY:-}" ]; }; then
            [ "${1:-}" = "--headless" ] || say "no display: running the headless equivalent"
            say "ttbtf compare --size 32: TT(1)/TT(2) against Tucker on the built-in material"
            exec "$VENV/bin/ttbtf" compare --size 32
        fi
        exec "$VENV/bin/ttbtf-gui" "$@"
        ;;
    *)
        say "unknown command '$cmd' (use run, test or setup)"
        exit 2
        ;;
esac
