"""Every notebook in notebooks/ runs top to bottom (at a tiny size)."""

import pathlib

import nbformat
import pytest
from nbclient import NotebookClient

from conftest import ROOT, VARIANT

NOTEBOOKS = sorted((ROOT / 'notebooks').glob('*.ipynb'))


@pytest.mark.parametrize('path', NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs(path: pathlib.Path, monkeypatch):
    monkeypatch.setenv('MI_SPLAT_NOTEBOOK_RES', '32')
    monkeypatch.setenv('MI_SPLAT_VARIANT', VARIANT)
    monkeypatch.setenv('MPLBACKEND', 'Agg')
    nb = nbformat.read(path, as_version=4)
    # (execute() raises on the first cell that fails)
    NotebookClient(nb, timeout=300, kernel_name='python3',
                   resources={'metadata': {'path': str(path.parent)}}).execute()
    code = [c for c in nb.cells if c.cell_type == 'code']
    assert code and all(c.execution_count is not None for c in code)
    # every notebook shows something: an image, a chart or a table
    shown = [o for c in code for o in c.get('outputs', [])
             if o.get('output_type') in ('display_data', 'execute_result')]
    assert shown, f'{path.name} displays nothing'


def test_there_are_notebooks():
    assert NOTEBOOKS
