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
    NotebookClient(nb, timeout=300, kernel_name='python3',
                   resources={'metadata': {'path': str(path.parent)}}).execute()
    errors = [o for c in nb.cells if c.cell_type == 'code' for o in c.get('outputs', [])
              if o.get('output_type') == 'error']
    assert not errors


def test_there_are_notebooks():
    assert NOTEBOOKS
