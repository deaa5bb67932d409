"""The README's test count is the suite's own (devtools/readme_tests.py writes it)."""

from __future__ import annotations

import re

import pytest

from devtools.readme_tests import MARKER, README


def _whole_suite(config: pytest.Config) -> bool:
    """A run of every test: the tests folder whole, no keywords, marks or deselection narrowing it."""
    option = config.option
    if option.keyword or option.markexpr or getattr(option, "lf", False) or option.deselect:
        return False
    tests = (config.rootpath / "tests").resolve()
    return all((config.invocation_params.dir / arg).resolve() == tests for arg in config.args)


def test_the_readme_states_the_number_of_tests_the_suite_collects(request):
    if not _whole_suite(request.config):
        pytest.skip("only a run of the whole suite knows the whole count")
    stated = MARKER.search(README.read_text())
    assert stated is not None, "the README has no tests:count marker"
    count = len(request.session.items)
    number = int(re.search(r"\d+", stated.group(0)).group(0))
    assert number == count, f"the README says {number} tests, the suite collects {count}: run `make readme-tests`"
