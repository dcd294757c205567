"""The notebooks run top to bottom (they are jupytext percent files; nbclient executes them).

Each executed notebook is stored in the documentation's jupyter-cache (``docs/_build/.jupyter_cache``,
keyed on the notebook's code), so the site's build in ``tests/test_site.py``, collected after this file,
renders these executions instead of running the notebooks a second time."""

from pathlib import Path

import pytest

pytestmark = pytest.mark.xdist_group("docs")  # the site's build (tests/test_site.py) follows on this worker

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.py"))
DOCS_CACHE = ROOT / "docs" / "_build" / ".jupyter_cache"


def test_there_are_notebooks():
    assert len(NOTEBOOKS) >= 4


def read_as_the_docs_do(path):
    """The notebook as docs/conf.py's ``nb_custom_formats`` reads it (the cache's key is computed from it)."""
    import jupytext

    return jupytext.reads(path.read_text(), fmt="py:percent")


def store_for_the_docs(executed, path):
    """Put the executed notebook where the docs' build (``nb_execution_mode = "cache"``) finds it.

    The cache is keyed on the code cells with their metadata, so the outputs go into the notebook as the
    docs read it (execution adds timing metadata to the cells, which would change the key)."""
    from jupyter_cache import get_cache
    from jupyter_cache.base import CacheBundleIn

    nb = read_as_the_docs_do(path)
    code = [c for c in nb.cells if c.cell_type == "code"]
    ran = [c for c in executed.cells if c.cell_type == "code"]
    assert [c.source for c in code] == [c.source for c in ran]
    for cell, done in zip(code, ran):
        cell.outputs, cell.execution_count = done.outputs, done.execution_count
    cache = get_cache(str(DOCS_CACHE))
    cache.cache_notebook_bundle(CacheBundleIn(nb, str(path)), check_validity=False, overwrite=True)
    assert cache.match_cache_notebook(read_as_the_docs_do(path)) is not None


@pytest.mark.slow  # a Jupyter kernel per notebook, each a small study
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs(path, tmp_path):
    from nbclient import NotebookClient

    nb = read_as_the_docs_do(path)
    NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors
    store_for_the_docs(nb, path)
