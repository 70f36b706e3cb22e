"""README's settings table is the one ``scripts/settings_table.py`` generates from the Settings model.

If this fails after a change to ``server/settings.py`` or ``quadsat serve``'s options, run
``python scripts/settings_table.py --write`` and commit README.md.
"""
from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

from server.commands.serve import OPTIONS
from server.settings import Settings

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def generator():
    spec = importlib.util.spec_from_file_location("settings_table", ROOT / "scripts" / "settings_table.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def readme_rows(generator):
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    rows = [line for line in generator.readme_table(text).splitlines() if line.startswith("| `")]
    return {re.match(r"\| `([A-Z_]+)`", row).group(1): [c.strip() for c in row.strip("|").split(" | ")] for row in rows}


def test_readme_lists_every_setting_and_nothing_else(readme_rows):
    expected = {f"QUADSAT_{name.upper()}" for name in Settings.model_fields}
    assert set(readme_rows) == expected


def test_readme_names_a_serve_option_exactly_where_quadsat_serve_has_one(readme_rows, generator):
    with_option = {name for name, cells in readme_rows.items() if cells[2] != "—"}
    assert with_option == {f"QUADSAT_{name.upper()}" for name in OPTIONS}
    for name, option in generator.serve_options().items():
        assert readme_rows[f"QUADSAT_{name.upper()}"][2] == option


def test_readme_table_is_the_generated_one(generator):
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert generator.readme_table(text) == generator.table(), (
        "README.md's settings table is out of date: run `python scripts/settings_table.py --write`")


def test_defaults_shown_are_the_models(readme_rows, generator):
    for name, field in Settings.model_fields.items():
        assert readme_rows[f"QUADSAT_{name.upper()}"][1] == generator.shown_default(name, field)
    assert readme_rows["QUADSAT_PORT"][1] == f"`{Settings.model_fields['port'].default}`"
