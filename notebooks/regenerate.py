"""Run every notebook of this folder top to bottom at its own default size
and save it with its outputs (``./run.sh notebooks``), so that a reader of
the repository sees the pictures and numbers."""

import os
import pathlib
import sys

import nbformat
from nbclient import NotebookClient

HERE = pathlib.Path(__file__).resolve().parent


def main(names=()):
    os.environ.pop('MI_SPLAT_NOTEBOOK_RES', None)        # each notebook's own size
    os.environ.pop('MPLBACKEND', None)                   # the kernel's inline figures
    paths = [HERE / n for n in names] if names else sorted(HERE.glob('*.ipynb'))
    for path in paths:
        _, nb = nbformat.validator.normalize(nbformat.read(path, as_version=4))
        nb = nbformat.from_dict(nb)
        NotebookClient(nb, timeout=1200, kernel_name='python3',
                       resources={'metadata': {'path': str(HERE)}}).execute()
        nbformat.write(nb, path)
        print(f'{path.name}: {path.stat().st_size / 1e3:.0f} kB with its outputs', flush=True)


if __name__ == '__main__':
    main(sys.argv[1:])
