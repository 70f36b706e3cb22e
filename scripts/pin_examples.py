"""Regenerate tests/data/example_fingerprints.json (only for an intended change of behaviour; say why in the commit)."""
import json, sys
from pathlib import Path
sys.path.insert(0, ".")
from tests.test_examples_pinned import fingerprint, EXAMPLE_FILES
out = {p.relative_to(Path("examples").resolve()).as_posix(): fingerprint(p) for p in EXAMPLE_FILES}
Path("tests/data/example_fingerprints.json").write_text(json.dumps(out) + "\n")
