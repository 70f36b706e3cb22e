#!/usr/bin/env bash
# Install quadsat into the project's virtual environment .venv (created on the first run, reused
# after), compile the simulator once, and run the main job: `quadsat serve` (REST API and web page
# on http://127.0.0.1:8000/, API docs at /docs, viser live 3D view on port 8080). Extra arguments
# go to `quadsat serve` (see `quadsat serve --help`), e.g. `--port 9000 --viser-port 9090`;
# QUADSAT_* environment variables work too. Ctrl-C stops it.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/venv.sh
quadsat_venv
quadsat_install
quadsat_warm_up
exec "$VENV_DIR/bin/quadsat" serve "$@"
