#!/usr/bin/env bash
# Install quadsat and run the main job: `quadsat serve` (REST API and web page on
# http://127.0.0.1:8000/, API docs at /docs, viser live 3D view on port 8080). Extra arguments go
# to `quadsat serve` (see `quadsat serve --help`); Ctrl-C stops it.
set -euo pipefail
cd "$(dirname "$0")/.."
python -m pip install --quiet --disable-pip-version-check -e .
exec quadsat serve "$@"
