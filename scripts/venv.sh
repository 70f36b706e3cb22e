# Sourced by scripts/run.sh and scripts/test.sh (from the repository root): create the project's
# virtual environment .venv, or reuse it when it is there, and install quadsat into it.
#
#   quadsat_venv            -> .venv exists and has pip; sets VENV_PYTHON
#   quadsat_install [EXTRA] -> pip install -e ".[EXTRA]" into .venv, skipped while pyproject.toml
#                              is unchanged since the last install of the same extras
#   quadsat_warm_up         -> compile the simulator once (later: load it from the cache, about a second)
#
# Nothing is installed into the system Python or the user's site-packages (PEP 668 systems such
# as Debian and Ubuntu refuse that anyway).

VENV_DIR=.venv
VENV_PYTHON="$VENV_DIR/bin/python"
MIN_PYTHON=3.11

quadsat_venv() {
    if [ -x "$VENV_PYTHON" ] && "$VENV_PYTHON" -m pip --version >/dev/null 2>&1; then
        return 0
    fi
    local python=${PYTHON:-python3}
    if ! command -v "$python" >/dev/null 2>&1; then
        echo "error: $python not found: install Python >= $MIN_PYTHON (Debian/Ubuntu: sudo apt-get install python3 python3-venv)" >&2
        exit 1
    fi
    if ! "$python" -c "import sys; sys.exit(sys.version_info < (${MIN_PYTHON/./, }))"; then
        echo "error: quadsat needs Python >= $MIN_PYTHON; $python is $("$python" --version 2>&1)." >&2
        echo "       Run with another interpreter: PYTHON=python3.12 bash $0" >&2
        exit 1
    fi
    echo "quadsat: creating the virtual environment $VENV_DIR (once; later runs reuse it)" >&2
    QUADSAT_FRESH_VENV=1
    local existed=""
    [ -e "$VENV_DIR" ] && existed=1   # e.g. half-made (no pip) by an earlier attempt: venv completes it
    if ! "$python" -m venv "$VENV_DIR" >/dev/null 2>&1; then
        [ -n "$existed" ] || rm -rf "$VENV_DIR"
        local version
        version=$("$python" -c 'import sys; print(f"{sys.version_info[0]}.{sys.version_info[1]}")')
        echo "error: $python cannot create a virtual environment (its venv/ensurepip module is missing)." >&2
        echo "       On Debian/Ubuntu install it with:  sudo apt-get install python3-venv python${version}-venv" >&2
        echo "       then run this script again." >&2
        exit 1
    fi
}

quadsat_install() {
    local target="."
    [ -n "${1:-}" ] && target=".[$1]"
    local stamp="$VENV_DIR/.quadsat-install-${1:-base}"
    local want
    want=$("$VENV_PYTHON" -c 'import hashlib, sys; print(hashlib.sha256(sys.stdin.buffer.read()).hexdigest())' <pyproject.toml)
    # The test extras include the base install, so a current test install satisfies run.sh too.
    for installed in "$stamp" "$VENV_DIR/.quadsat-install-test"; do
        if [ -f "$installed" ] && [ "$(cat "$installed")" = "$want" ]; then
            return 0
        fi
    done
    if [ -n "${QUADSAT_FRESH_VENV:-}" ]; then
        echo "quadsat: installing $target into $VENV_DIR (first time: one to two minutes)…" >&2
    else
        echo "quadsat: installing $target into $VENV_DIR (not installed yet, or pyproject.toml changed since)…" >&2
    fi
    local start=$SECONDS
    "$VENV_PYTHON" -m pip install --quiet --disable-pip-version-check -e "$target"
    echo "quadsat: installed in $((SECONDS - start)) s" >&2
    echo "$want" >"$stamp"
}

quadsat_warm_up() {
    "$VENV_DIR/bin/quadsat" warm-up
}
