"""README's set-up is two commands, and CI runs exactly the README's test command."""
from __future__ import annotations

import re
import shlex
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _setup_commands() -> list[str]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## Set up on a fresh machine", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```bash\n(.*?)```", section, re.S).group(1)
    return [line.split("#", 1)[0].strip() for line in block.splitlines() if line.split("#", 1)[0].strip()]


def test_readme_sets_up_with_exactly_the_two_scripts():
    assert _setup_commands() == ["bash scripts/run.sh", "bash scripts/test.sh"]
    for script in ("run.sh", "test.sh"):
        assert (ROOT / "scripts" / script).is_file()


def test_ci_runs_exactly_the_readme_test_command():
    lines = [line.strip() for line in (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()]
    commands = [line for line in lines if line and not line.startswith("#")
                and not line.startswith("set ") and not line.startswith("cd ")]
    assert len(commands) == 1
    words = shlex.split(commands[0])
    if words[0] == "exec":
        words = words[1:]
    assert " ".join(words) == _setup_commands()[1]


def test_both_scripts_use_the_project_virtual_environment():
    for script in ("run.sh", "test.sh"):
        text = (ROOT / "scripts" / script).read_text(encoding="utf-8")
        assert "source scripts/venv.sh" in text and "quadsat_venv" in text and "quadsat_warm_up" in text
    assert "VENV_DIR=.venv" in (ROOT / "scripts" / "venv.sh").read_text(encoding="utf-8")
