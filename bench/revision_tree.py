"""What the benches that compare this tree with an earlier revision share: the revision checked out
into a temporary ``git worktree``, and a worker script run in a fresh interpreter of this
environment with only one tree's sources on the path (and that tree's own compiled cache)."""
from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent


@contextlib.contextmanager
def revision_tree(rev: str, scratch: Path) -> Iterator[Path]:
    """``rev`` checked out (detached) under ``scratch``; the worktree is removed afterwards."""
    tree = scratch / "tree"
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "--quiet", str(tree), rev], check=True)
    try:
        yield tree
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], check=False)


def run_worker(tree: Path, script: str, args: Sequence[str], timeout_s: float) -> dict[str, Any]:
    """Run ``script`` (Python source) with ``args`` in a fresh interpreter importing ``tree``'s sources;
    return the JSON object on its last line of output, which must name the ``sim_core`` it imported
    (``"tree": sim_core.__file__``)."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    env.pop("NUMBA_CACHE_DIR", None)  # each tree keys its own compiled cache on its own sources
    done = subprocess.run([sys.executable, "-c", script, *args], cwd=tempfile.gettempdir(), env=env,
                          capture_output=True, text=True, timeout=timeout_s)
    if done.returncode != 0:
        raise RuntimeError(f"{tree} {' '.join(args)} failed:\n{done.stderr[-3000:]}")
    figures = json.loads(done.stdout.strip().splitlines()[-1])
    if not figures["tree"].startswith(str(tree)):
        raise RuntimeError(f"the worker imported {figures['tree']}, not the tree under {tree}")
    return figures
