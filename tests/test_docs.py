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
