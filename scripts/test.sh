#!/usr/bin/env bash
# Install everything the tests need into the project's virtual environment .venv (created on the
# first run, reused after), compile the simulator once, then run the tests. Arguments go to pytest
# (e.g. `bash scripts/test.sh tests/test_quaternion.py -x`); without any, every test runs.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/venv.sh

# --- pytest options: the one place where they are set --------------------------------------------
# (pyproject.toml's [tool.pytest.ini_options] holds the settings every pytest run shares.)
# Two workers (pytest-xdist), a test module per worker at a time so that module-scoped servers start once.
PYTEST_OPTIONS=(-q -n 2 --dist loadscope)

quadsat_venv
quadsat_install test
if ! command -v chromium >/dev/null 2>&1; then
    # Browser tests drive Debian's chromium; Playwright's own browser download is not used.
    echo "quadsat: installing Debian's chromium for the browser tests…" >&2
    sudo=""
    [ "$(id -u)" -ne 0 ] && command -v sudo >/dev/null 2>&1 && sudo="sudo"
    ($sudo apt-get update -qq && DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq chromium >/dev/null) \
        || echo "warning: could not install chromium; the browser tests will fail" >&2
fi
quadsat_warm_up
exec "$VENV_PYTHON" -m pytest "${PYTEST_OPTIONS[@]}" "$@"
