"""Each package's public API: every name its `__init__` exports resolves, and its usage example runs."""

from __future__ import annotations

import doctest
import importlib

import pytest

PACKAGES = ["devices", "cube", "world", "datasets", "perception", "motion", "cell", "records"]


@pytest.mark.parametrize("name", PACKAGES)
def test_every_exported_name_resolves_to_the_object_its_module_defines(name):
    pkg = importlib.import_module(f"spectralgrasp.{name}")
    assert pkg.__all__, f"spectralgrasp.{name} exports nothing"
    for attr in pkg.__all__:
        obj = getattr(pkg, attr)
        home = getattr(obj, "__module__", None)
        if home is not None and callable(obj):  # a class or function: defined in this package
            assert home.startswith(f"spectralgrasp.{name}."), (attr, home)


@pytest.mark.parametrize("name", PACKAGES)
def test_the_usage_example_in_the_package_docstring_runs(name):
    pkg = importlib.import_module(f"spectralgrasp.{name}")
    finder = doctest.DocTestFinder(recurse=False)
    tests = finder.find(pkg, f"spectralgrasp.{name}")
    examples = [t for t in tests if t.examples]
    assert examples, f"spectralgrasp.{name} has no usage example in its docstring"
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    for t in examples:
        runner.run(t)
    assert runner.summarize(verbose=False).failed == 0


def test_a_name_that_is_not_exported_is_an_attribute_error():
    import spectralgrasp.perception as perception

    with pytest.raises(AttributeError):
        perception.no_such_name  # noqa: B018
