"""Settings for the whole suite: its output names the browser the browser tests ran with; the
tiny mission (tests/missions.py) is a fixture of every folder. (No other folder that sorts
before this file may hold a conftest.py: ``--doctest-modules`` imports this one as the module
``conftest`` too, and fails when another folder's is already imported under that name.)"""

import pytest
from missions import mission  # noqa: F401  (a fixture)
from webdriver import versions

_BROWSER = pytest.StashKey[bool]()


def pytest_report_header(config):
    return f"browser tests: {versions()}"


def pytest_collection_modifyitems(config, items):
    config.stash[_BROWSER] = any("chromium" in item.keywords for item in items)


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    # Also under -q (make test), where the header is not shown.
    if config.get_verbosity() < 0 and config.stash.get(_BROWSER, False):
        terminalreporter.write_line(f"browser tests: {versions()}")
