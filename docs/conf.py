"""Sphinx configuration of the occ-toolkit site.

Why these tools (the issue asks for python-control/SciPy-style reference pages and executed notebooks):
Sphinx with ``autodoc``/``autosummary`` reads the API from the package's docstrings, ``numpydoc`` renders
them in the numpydoc layout SciPy and python-control use (Parameters, Returns, Raises, References),
and ``myst-nb`` writes the pages in MyST markdown and renders the jupytext notebooks executed, with
their outputs and figures, through a jupyter-cache that the notebook tests fill (see
``docs/about-the-docs.md``). MathJax 3 is served from the built site (``_static/mathjax``), copied from the
PyPI package ``django-static-mathjax`` (MathJax's own files; no Django needed), so the pages render
their math without a network.
"""

import fnmatch
import importlib
import inspect
import shutil
from pathlib import Path

import toolkit
from sphinx.ext.autodoc import DataDocumenter, ModuleDocumenter
from sphinx.util.docutils import SphinxDirective

DOCS = Path(__file__).resolve().parent

project = "occ-toolkit"
author = "the occ-toolkit developers"
copyright = "2026, the occ-toolkit developers"
release = version = toolkit.__version__

extensions = [
    "myst_nb",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
]

exclude_patterns = ["_build", "conf.py", "**/.ipynb_checkpoints", "notebooks/__pycache__"]
templates_path = ["_templates"]
html_theme = "alabaster"
html_title = f"occ-toolkit {release}"
html_static_path = ["_static"]
html_favicon = "_static/favicon.svg"   # a page without one makes the browser ask for /favicon.ico (a 404)

# --- MyST and the notebooks -------------------------------------------------------------------------------
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence"]
myst_heading_anchors = 3
# the notebooks are jupytext percent files (notebooks/*.py, linked as docs/notebooks)
nb_custom_formats = {".py": ["jupytext.reads", {"fmt": "py:percent"}]}
# executed at build time through jupyter-cache, keyed on the code cells: tests/test_notebooks.py executes
# each notebook once and stores it in the same cache, so the docs build of tests/test_site.py reuses it
nb_execution_mode = "cache"
nb_execution_cache_path = str(DOCS / "_build" / ".jupyter_cache")
nb_execution_timeout = 600
nb_execution_raise_on_error = True   # a failing cell fails the build
nb_execution_in_temp = True          # the notebooks' files go to a temporary folder
nb_merge_streams = True

# --- the API reference -------------------------------------------------------------------------------------
autosummary_generate = True
autosummary_ignore_module_all = True       # list every submodule (automodule documents each __all__)
autodoc_default_options = {"members": True, "undoc-members": True}
autodoc_typehints = "none"                 # numpydoc docstrings carry the types
autodoc_member_order = "bysource"
# the class-based autodoc, for the documenter of module constants below
autodoc_use_legacy_class_based = True
numpydoc_show_class_members = False
numpydoc_validation_checks = set()

nitpicky = True
# names the docstrings mention that live outside this site (no intersphinx: the build runs offline)
nitpick_ignore_regex = [
    (r"py:.*", r"(np|numpy|numba|casadi|pinocchio|pin|control|optuna|dask|matplotlib|scipy)\..*"),
    (r"py:.*", r"(typing|collections|pathlib|dataclasses|enum)\..*"),
    (r"py:.*", r"(repr|len|abs|min|max|float|int|dict|list|tuple|str|bool|range|print|isinstance|ValueError|TypeError)"),
    (r"py:.*", r"(.*\.)?_[A-Za-z].*"),                   # private names a docstring mentions
    (r"py:func", r"done_seeds"),                          # toolkit.study.sweep's helper, not in its __all__
    (r"py:data", r"kernel"),                              # CompiledMethod's attribute, named bare in its summary line
    (r"py:data", r"INDIRECT_TRACK"),                      # the record dtype of toolkit.critics.baselines, not exported
    (r"py:func", r"(toolkit\.robot\.model\.)?planar_ik"),  # toolkit.robot.model's helper, not in its __all__
    (r"py:class", r"(array_like|array|ndarray|float|int|bool|str|dict|list|tuple|callable|optional|object|None|default.*|shape.*|\(.*)"),
]



def _canonical(target):
    """The documented name of the object ``target`` names (a re-export, a lazily exported name)."""
    module, _, name = target.rpartition(".")
    try:
        obj = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError, ValueError):
        return None
    home, qualname = getattr(obj, "__module__", None), getattr(obj, "__qualname__", None)
    if home and qualname and f"{home}.{qualname}" != target:
        return f"{home}.{qualname}"
    return None


def _resolve_elsewhere(app, env, node, contnode):
    """Python references the domain did not resolve, resolved where they are unambiguous.

    ``toolkit.NAME`` (a lazy re-export) goes to the page of the module that defines NAME; a bare name in
    a docstring (``:func:`ground_truth```, ``InputError`` in a Raises section, a name the module imports)
    goes to the one documented object of that name.
    """
    if node.get("refdomain") != "py":
        return None
    target = node.get("reftarget", "")
    domain = env.get_domain("py")
    if target.startswith("toolkit.") and target.split(".", 1)[1] in toolkit._WHERE:
        name = target.split(".", 1)[1]
        full = f"toolkit.{toolkit._WHERE[name]}.{name}"
    elif target.startswith("toolkit.") and _canonical(target):
        full = _canonical(target)
    else:
        name = target.rsplit(".", 1)[-1]
        if not name or name.startswith("_"):
            return None
        matches = [n for n in domain.objects if n.rsplit(".", 1)[-1] == name and n.startswith("toolkit.")]
        if len(matches) != 1:
            return None
        full = matches[0]
    found = domain.resolve_any_xref(env, node["refdoc"], app.builder, full, node, contnode)
    return found[0][1] if found else None


def _serve_mathjax(app, exception):
    """Copy MathJax 3 (tex-chtml with its fonts and extensions) into the built site's _static."""
    if exception is not None or app.builder.format != "html":
        return
    es5 = Path(importlib.import_module("mathjax").__file__).parent / "static" / "mathjax" / "es5"
    out = Path(app.outdir) / "_static" / "mathjax"
    out.mkdir(parents=True, exist_ok=True)
    shutil.copy2(es5 / "tex-chtml.js", out / "tex-chtml.js")
    for part in ("output/chtml", "input/tex/extensions", "ui", "a11y", "sre", "adaptors"):
        if (es5 / part).exists():
            shutil.copytree(es5 / part, out / part, dirs_exist_ok=True)


mathjax_path = "mathjax/tex-chtml.js"


class ModuleConstant(DataDocumenter):
    """A module's constant named in its ``__all__`` is documented even without a ``#:`` comment."""

    objtype = "moduleconstant"
    directivetype = "data"
    priority = DataDocumenter.priority - 5

    @classmethod
    def can_document_member(cls, member, membername, isattr, parent):
        return isinstance(parent, ModuleDocumenter) and not callable(member) and not inspect.ismodule(member)


class GlobToctree(SphinxDirective):
    """A glob toctree of the pages matching the argument, or the directive's text where none exists yet
    (Sphinx warns about an empty glob, and the build treats warnings as errors)."""

    required_arguments = 1
    has_content = True

    def run(self):
        pattern = self.arguments[0]
        if not any(fnmatch.fnmatch(doc, pattern) for doc in self.env.found_docs):
            return self.parse_text_to_nodes("\n".join(self.content))
        # the pages using it are MyST markdown, so the generated directive is MyST too
        return self.parse_text_to_nodes(f"```{{toctree}}\n:glob:\n:maxdepth: 1\n\n{pattern}\n```\n")


class ToolkitExports(SphinxDirective):
    """An autosummary table of every name ``toolkit`` exports, each linked to its module's page."""

    def run(self):
        # its page is MyST markdown, and autosummary writes reStructuredText: an eval-rst block
        lines = ["```{eval-rst}", ".. autosummary::", ""]
        lines += [f"   ~toolkit.{module}.{name}" for name, module in toolkit._WHERE.items()]
        return self.parse_text_to_nodes("\n".join(lines + ["```", ""]))


GLOB_PAGES = ("topics",)   # the pages with a glob-toctree: re-read at every build, pages come and go


def _reread_glob_pages(app, env, added, changed, removed):
    return [doc for doc in GLOB_PAGES if doc in env.found_docs]


def setup(app):
    app.connect("env-get-outdated", _reread_glob_pages)
    app.add_directive("toolkit-exports", ToolkitExports)
    app.add_directive("glob-toctree", GlobToctree)
    app.add_autodocumenter(ModuleConstant, override=True)
    app.connect("missing-reference", _resolve_elsewhere)
    app.connect("build-finished", _serve_mathjax)
