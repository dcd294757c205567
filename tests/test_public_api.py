"""The public face: ``toolkit`` re-exports the public API lazily (PEP 562), as python-control exports
``control.dare``; ``import toolkit`` stays light (the command line's ``--help`` relies on it)."""

import subprocess
import sys

import toolkit


def test_every_exported_name_resolves_to_its_module():
    for name in toolkit.__all__:
        obj = getattr(toolkit, name)
        module = f"toolkit.{toolkit._WHERE[name]}"
        assert getattr(sys.modules[module], name) is obj, name
        assert name in dir(toolkit)


def test_import_toolkit_loads_nothing_heavy():
    code = "import sys, toolkit; print(sorted(m for m in ('numpy', 'numba', 'control', 'pinocchio', 'casadi', 'matplotlib') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_unknown_name_is_an_attribute_error_naming_it():
    try:
        toolkit.no_such_name
    except AttributeError as e:
        assert "no_such_name" in str(e)
    else:
        raise AssertionError("toolkit.no_such_name resolved")


def test_the_python_example_of_the_readme_names_exist():
    # the ten-line example of README.md and docs/getting-started.md uses these
    for name in ("build_scenario", "run", "frozen_dare"):
        assert name in toolkit.__all__
