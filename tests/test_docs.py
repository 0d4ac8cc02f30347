"""The README and the generated docs agree: the README's results table is
the one `benchmarks/report.py` wrote into docs/results.md, its parameter
table names every documented parameter, and it stays short."""

import re

from conftest import ROOT
from test_settings import README_DEFAULTS


def _readme():
    return (ROOT / 'README.md').read_text()


def test_readme_results_are_docs_results():
    block = re.search(r'<!-- results -->\n(.*?)<!-- /results -->', _readme(), re.S)
    assert block and block.group(1).count('\n| ') >= 3, 'README has no results table'
    assert block.group(1).strip() in (ROOT / 'docs' / 'results.md').read_text()


def test_readme_parameter_table_names_the_documented_parameters():
    table = _readme().split('## Parameters', 1)[1].split('\n## ', 1)[0]
    for name in README_DEFAULTS:
        assert f'`{name}`' in table, name
    assert '`min_radius`' not in table          # an internal setting


def test_readme_is_short():
    assert len(_readme().splitlines()) <= 160


def test_requires_python_is_what_the_package_is_checked_on():
    """``requires-python`` claims the lowest version CI runs the suite on
    (this interpreter's), and every module parses for that version's
    grammar (a Python 3.9 claim once hid code 3.9 cannot import)."""
    import ast
    import sys
    claim = re.search(r'requires-python = ">=(\d+)\.(\d+)"', (ROOT / 'pyproject.toml').read_text())
    lowest = (int(claim.group(1)), int(claim.group(2)))
    assert lowest <= sys.version_info[:2]
    assert lowest == (3, 11), 'CI runs 3.11: claim what it checks'
    for path in (ROOT / 'mi_splat').rglob('*.py'):
        ast.parse(path.read_text(), str(path), feature_version=lowest)
