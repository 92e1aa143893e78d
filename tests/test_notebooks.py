"""Every notebook in notebooks/ runs top to bottom, writing its recordings to a temporary folder."""

from __future__ import annotations

from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


def test_there_are_notebooks():
    assert [p.name[:2] for p in NOTEBOOKS] == ["01", "02", "03", "04", "05", "06", "07", "08"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs(path, tmp_path, monkeypatch):
    import nbformat
    from nbclient import NotebookClient

    monkeypatch.setenv("IKT_OUTPUT_DIR", str(tmp_path))  # the kernel inherits it
    notebook = nbformat.read(path, as_version=4)
    NotebookClient(notebook, timeout=120, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    errors = [o for c in notebook.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors
    recordings = sorted(tmp_path.glob("*.html"))
    assert recordings, "each notebook writes at least one recording"
    for recording in recordings:
        assert recording.name.startswith(path.name[:2])  # named after its notebook
        assert 'id="ikt-scene"' in recording.read_text(encoding="utf-8")
