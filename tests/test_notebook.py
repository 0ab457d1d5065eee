"""docs/examples/quickstart.ipynb runs top to bottom in a real Jupyter kernel, and the
API's tables have named columns with or without pandas."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent


def test_quickstart_notebook_executes() -> None:
    import nbformat
    from nbclient import NotebookClient

    path = REPO / "docs" / "examples" / "quickstart.ipynb"
    nb = nbformat.read(path, as_version=4)  # type: ignore[no-untyped-call]  # nbformat: no annotations
    NotebookClient(nb, timeout=600, kernel_name="python3").execute()
    out = "".join(
        o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
    )
    assert "roll" in out and "phase: DONE" in out, out


def test_tables_without_pandas(monkeypatch: pytest.MonkeyPatch) -> None:
    from quadmrac_offboard.control.trace import TRACE_COLUMNS
    from quadmrac_offboard.results import table

    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas now fails
    rows = np.arange(2.0 * len(TRACE_COLUMNS)).reshape(2, -1)
    t = table(rows)
    assert isinstance(t, np.ndarray) and t.dtype.names == TRACE_COLUMNS
    assert t["theta_hat_roll"][1] == rows[1, TRACE_COLUMNS.index("theta_hat_roll")]
