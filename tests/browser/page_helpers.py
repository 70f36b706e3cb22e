"""Small helpers the browser tests share: locate a form field by its scenario path, wait for the
page's debounced answers (mapping preview, server validation), run and read the stored run back."""
from __future__ import annotations

SAT = "reference.satellite"
LAB = "reference.lab"


def field(page, path):
    """The input bound to the scenario path ``path`` (vector components: ``path.0`` …)."""
    return page.locator(f'[name="{path}"]')


def error_of(page, path):
    """The error text shown next to the field of ``path``."""
    return page.locator(f'.field[data-path="{path}"] .field-error')


def mapping_updates(page) -> int:
    """How many mapping previews the page has shown."""
    return int(page.get_attribute("#mapping", "data-updates") or 0)


def wait_mapping_after(page, count: int) -> None:
    """Wait for a mapping preview newer than the ``count``-th."""
    page.wait_for_function(
        f"(() => {{ const m = document.querySelector('#mapping'); return Number(m.dataset.updates) > {count} && m.dataset.state === 'ready'; }})()")


def settle(page) -> None:
    """Wait until the server has accepted the form as it is now."""
    page.wait_for_function("() => document.querySelector('#scenario-form').dataset.validation === 'valid'")


def run_and_fetch(page, server, timeout_ms: int = 120_000, button: str = "#run-button") -> dict:
    """Press Run (or ``button``), wait for this run's results and answer the stored run
    (``GET /api/runs/{id}``; a formation's for a formation)."""
    previous = page.get_attribute("#tab-results", "data-run-id") or ""
    page.click(button)
    page.wait_for_function(
        "prev => { const t = document.querySelector('#tab-results');"
        " return (t.dataset.state === 'ready' && (t.dataset.runId || '') !== prev) || t.dataset.state === 'error'; }",
        arg=previous, timeout=timeout_ms)
    state = page.get_attribute("#tab-results", "data-state")
    assert state == "ready", f"the run failed: {page.inner_text('#run-state')} {page.inner_text('#form-errors')}"
    return server.get(f"/api/runs/{page.get_attribute('#tab-results', 'data-run-id')}")
