#!/usr/bin/env bash
# Install quadsat and run the main job.
set -euo pipefail
cd "$(dirname "$0")/.."
python -m pip install --quiet --disable-pip-version-check -e .
exec quadsat simulate examples/hover_pd.json
