"""The public API (``toolkit.__all__``) carries numpydoc docstrings whose sections say what it takes,
returns and raises, cite the paper's equations it implements, and hold examples that run.

The rules checked for every exported name:

* a function: ``Parameters`` naming exactly the parameters of its signature, ``Returns`` (it returns a
  value), ``Examples``;
* a class: its class docstring has ``Parameters`` or ``Attributes`` (a dataclass, a NamedTuple, a
  critic's settings) and ``Examples``;
* ``Raises`` naming ``InputError`` / ``DivergenceError`` wherever the object's own code raises them
  (the function's body; a class's ``__init__`` / ``__post_init__``), read from the source, so a new
  ``raise`` without its docstring line fails here;
* ``References`` holding the paper's equation numbers of :data:`EQUATIONS` for the objects that
  implement them.

The examples run as doctests (cheap ones: a short scenario, the ``lqr`` method); those that run the
engine are in the slow lane (:data:`ENGINE_EXAMPLES`).
"""

import doctest
import inspect
import re

import numpy as np
import pytest
from numpydoc.docscrape import ClassDoc, FunctionDoc

import toolkit

# the paper's equations each object implements (the numbers its References section must cite)
EQUATIONS = {
    "Environment": ["(1)"],
    "paper_profile": ["(53)"],
    "abrupt_profile": ["(53)"],
    "Reference": ["(46)"],
    "Weights": ["(44)"],
    "AugmentedProblem": ["(48)", "(49)"],
    "augment": ["(47)"],
    "RiccatiSolution": ["(18)"],
    "q_matrix": ["(14)", "(15)"],
    "gain_from_q": ["(16)"],
    "backward_riccati": ["(9)"],
    "forward_riccati": ["(7)", "(8)"],
    "GroundTruth": ["(7)", "(9)"],
    "ground_truth": ["(7)", "(9)"],
    "PaperCritic": ["(38)", "(39)", "(40)", "(41)", "(42)", "(52)"],
    "LSTDQCritic": ["(21)", "(52)"],
    "DriftCritic": ["(21)", "(43)"],
    "LQRMethod": ["(9)", "(16)"],
    "IndirectMethod": ["(40)", "(41)"],
    "Method": ["(51)"],
    "certify_gains": ["(46)", "(50)"],
    "run": ["(43)"],
}

# the errors of the toolkit a Raises section must name where the code raises them
ERRORS = ("InputError", "DivergenceError", "WorkspaceError", "JointLimitError")

NAMES = list(toolkit.__all__)

# the names whose docstrings are not written yet, with the reason (strict: a written one fails here until
# it leaves this list)
NOT_YET: dict = {}  # a name whose numpydoc is still to be written, with the reason (a strict xfail)

# the examples that run Algorithm 2 through the engine (a fused driver, the stepwise loop, the robot
# loop): seconds warm, minutes where an edit of a kernel's module makes Numba compile them again
ENGINE_EXAMPLES = {"RunResult", "run", "verify", "compare", "tune", "run_sweep", "RobotTrace",
                   "simulate_robot"}


def _params(slow=()):
    marks = {name: [pytest.mark.xfail(strict=True, reason=reason)] for name, reason in NOT_YET.items()}
    for name in slow:
        marks.setdefault(name, []).append(pytest.mark.slow)
    return [pytest.param(name, marks=marks.get(name, ()), id=name) for name in NAMES]


def _doc(obj):
    if inspect.isclass(obj):
        return ClassDoc(obj, config={"show_class_members": False})
    return FunctionDoc(obj)


def _own_source(obj):
    """The code whose raises the docstring answers for: a function's body, a class's constructor."""
    if not inspect.isclass(obj):
        return inspect.getsource(obj)
    parts = []
    for f in ("__init__", "__post_init__", "__new__"):
        if f in obj.__dict__ and inspect.isfunction(obj.__dict__[f]):
            try:
                parts.append(inspect.getsource(obj.__dict__[f]))
            except OSError:   # a dataclass's generated __init__ has no source (its checks are in __post_init__)
                pass
    return "\n".join(parts)


def _section_text(doc, section):
    entries = doc[section]
    if entries and isinstance(entries[0], str):
        return "\n".join(entries)
    return "\n".join(" ".join([p.name, p.type, *p.desc]) for p in entries)


def _signature_names(obj):
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):
        return None
    names = []
    for p in sig.parameters.values():
        if p.name in ("self", "cls"):
            continue
        prefix = {p.VAR_POSITIONAL: "*", p.VAR_KEYWORD: "**"}.get(p.kind, "")
        names.append(prefix + p.name)
    return names


def _documented_names(doc):
    names = []
    for p in doc["Parameters"]:
        names += [n.strip() for n in p.name.split(",")]
    return names


@pytest.mark.parametrize("name", _params())
def test_numpydoc_sections(name):
    obj = getattr(toolkit, name)
    doc = _doc(obj)
    missing = []
    if inspect.isclass(obj):
        if not (doc["Parameters"] or doc["Attributes"]):
            missing.append("Parameters or Attributes")
    else:
        expected = _signature_names(obj)
        documented = _documented_names(doc)
        if not documented and expected:
            missing.append("Parameters")
        elif expected is not None and documented != expected:
            missing.append(f"Parameters matching the signature {expected} (documented: {documented})")
        returns_none = inspect.signature(obj).return_annotation in (None, "None")  # "None": postponed annotations
        if not returns_none and not (doc["Returns"] or doc["Yields"]):
            missing.append("Returns")
    if not doc["Examples"]:
        missing.append("Examples")
    raised = sorted(set(re.findall(r"raise (\w+)\(", _own_source(obj))) & set(ERRORS))
    raises_text = _section_text(doc, "Raises") if doc["Raises"] else ""
    for error in raised:
        if error not in raises_text:
            missing.append(f"Raises naming {error}")
    references = "\n".join(doc["References"])
    for eq in EQUATIONS.get(name, ()):
        if eq not in references:
            missing.append(f"References citing {eq}")
    assert not missing, f"{name}: missing {missing}"


def test_every_listed_name_is_exported():
    assert set(EQUATIONS) | set(NOT_YET) | ENGINE_EXAMPLES <= set(NAMES)


@pytest.mark.parametrize("name", _params(slow=ENGINE_EXAMPLES))
def test_examples_run(name):
    obj = getattr(toolkit, name)
    finder = doctest.DocTestFinder(recurse=False)
    tests = finder.find(obj, name, globs={"np": np, "toolkit": toolkit})
    examples = [t for t in tests if t.examples]
    if not examples:
        pytest.skip(f"{name} has no examples (test_numpydoc_sections asks for them)")
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    for t in examples:
        runner.run(t)
    result = runner.summarize(verbose=False)
    assert result.failed == 0, f"{name}: {result.failed} of {result.attempted} examples failed"
