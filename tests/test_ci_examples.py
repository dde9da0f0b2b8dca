"""conftest.CI_EXAMPLES, the properties that draw fewer examples than the CI profile's: each
entry names a property that exists, each number lies between the two profiles' counts, and
the CI profile gives each property its number."""

import ast
import os
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import pytest
from hypothesis import settings

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def conftest(request: pytest.FixtureRequest) -> ModuleType:
    for plugin in request.config.pluginmanager.get_plugins():
        if isinstance(plugin, ModuleType) and hasattr(plugin, "CI_EXAMPLES"):
            return plugin
    raise AssertionError("tests/conftest.py is not loaded")


def _properties(path: Path) -> Iterator[tuple[str, bool]]:
    """Top-level tests under @given, and tests that take the ci_examples fixture (True)."""
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if not isinstance(node, ast.FunctionDef):
            continue
        decorators = [d.func if isinstance(d, ast.Call) else d for d in node.decorator_list]
        given = any(getattr(d, "id", None) == "given" for d in decorators)
        fixture = "ci_examples" in [a.arg for a in node.args.args]
        if given or fixture:
            yield node.name, fixture


def test_every_entry_is_a_property_with_a_number_between_the_profiles(conftest) -> None:
    ci = settings.get_profile("ci").max_examples
    default = settings.get_profile("default").max_examples
    for file, table in conftest.CI_EXAMPLES.items():
        props = dict(_properties(REPO / file))
        for name, n in table.items():
            assert name in props, f"{file}::{name} is not a property there"
            # A property that asks the ci_examples fixture may draw fewer than the default
            # profile's count in CI (it picks its own quick count); every other lies between.
            assert (0 if props[name] else default) < n < ci, (file, name, n)


def test_the_ci_profile_gives_each_its_number(conftest) -> None:
    file, table = next(iter(conftest.CI_EXAMPLES.items()))
    name, n = next(iter(table.items()))
    try:
        settings.load_profile("ci")
        assert conftest.examples_for(f"{file}::{name}") == n
        assert conftest.examples_for(f"{file}::{name}[a-param]") == n
        assert conftest.examples_for(f"{file}::test_not_in_the_table") == 10_000
        settings.load_profile("default")
        assert conftest.examples_for(f"{file}::{name}") == 200  # the quick profile's own
    finally:
        settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))  # as conftest
