"""The documentation site: it builds with warnings as errors (nitpicky: every cross reference resolves,
every notebook cell runs), and a headless Chromium reads it without console errors, with its images,
its math (MathJax served by the site itself) and its search.

Collected after tests/test_notebooks.py, whose executions the build takes from the docs' jupyter-cache
(see docs/about-the-docs.md); run alone, the build executes the notebooks itself.
"""

import functools
import http.server
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("docs")]  # after the notebooks, on their worker (conftest)

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"

# the pages the browser opens: (path, what must be on it)
LANDING = "index.html"
API_PAGE = "api/generated/toolkit.truth.riccati.html"
NOTEBOOK_PAGE = "notebooks/02_ground_truth.html"
REPRODUCE_PAGE = "reproduce.html"
METHOD_PAGE = "method.html"


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    prebuilt = os.environ.get("OCC_SITE_DIR")  # a site built by the README's command: check it, don't build
    if prebuilt:
        return Path(prebuilt), subprocess.CompletedProcess([], 0, "", "")
    out = tmp_path_factory.mktemp("site")
    cmd = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-n", "-b", "html",
           "-d", str(out / "doctrees"), str(ROOT / "docs"), str(out / "html")]
    start = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=3600, cwd=ROOT)
    print(f"sphinx build: {time.perf_counter() - start:.1f} s")
    assert res.returncode == 0, f"the docs build failed:\n{res.stderr[-8000:]}"
    return out / "html", res


def test_site_builds_with_warnings_as_errors(site):
    if os.environ.get("OCC_SITE_DIR"):
        pytest.skip("OCC_SITE_DIR: checking a site built elsewhere")
    html, res = site
    assert "WARNING" not in res.stderr, res.stderr[-8000:]
    for page in (LANDING, API_PAGE, NOTEBOOK_PAGE, REPRODUCE_PAGE, METHOD_PAGE, "search.html"):
        assert (html / page).is_file(), page


def test_every_export_has_an_api_entry(site):
    import toolkit

    html, _ = site
    for name, module in toolkit._WHERE.items():
        page = (html / "api" / "generated" / f"toolkit.{module}.html").read_text()
        assert f'id="toolkit.{module}.{name}"' in page, f"toolkit.{name} is not documented"


def test_notebooks_render_executed_with_figures(site):
    html, _ = site
    for path in sorted((ROOT / "notebooks").glob("*.py")):
        page = (html / "notebooks" / f"{path.stem}.html").read_text()
        assert "cell_output" in page, f"{path.stem} has no outputs"
        assert "<img" in page, f"{path.stem} has no figure"


def test_math_is_served_by_the_site_not_a_cdn(site):
    html, _ = site
    assert (html / "_static" / "mathjax" / "tex-chtml.js").is_file()
    assert (html / "_static" / "mathjax" / "output" / "chtml" / "fonts" / "woff-v2").is_dir()
    page = (html / METHOD_PAGE).read_text()
    assert "_static/mathjax/tex-chtml.js" in page
    for p in html.rglob("*.html"):
        assert "cdn.jsdelivr.net" not in p.read_text(), p


# --- the browser ---------------------------------------------------------------------------------------------

class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass


@pytest.fixture(scope="module")
def served(site):
    html, _ = site
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(_QuietHandler, directory=str(html)))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}/"
    server.shutdown()


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    if not (os.path.exists(CHROMIUM) and os.path.exists(CHROMEDRIVER)):
        pytest.skip("Debian's chromium and chromium-driver are not installed (apt-get install -y chromium chromium-driver)")
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        pytest.skip("selenium is not installed (pip install -e '.[test]')")
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--disable-dev-shm-usage", f"--user-data-dir={tmp_path_factory.mktemp('chromium-profile')}"):
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(executable_path=CHROMEDRIVER), options=options)
    driver.set_page_load_timeout(60)
    yield driver
    driver.quit()


def _wait(driver, script, timeout=30.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = driver.execute_script(script)
        if value:
            return value
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for: {script}")


def _open(driver, url):
    driver.get(url)
    _wait(driver, "return document.readyState === 'complete'")
    _wait(driver, "return Array.from(document.images).every(i => i.complete)")
    return driver


def _console_errors(driver):
    return [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]


def _only_local_requests(driver, base):
    urls = driver.execute_script("return performance.getEntriesByType('resource').map(e => e.name)")
    return [u for u in urls if not u.startswith(base) and not u.startswith("data:")]


@pytest.mark.parametrize("page", [LANDING, API_PAGE, NOTEBOOK_PAGE, REPRODUCE_PAGE, METHOD_PAGE])
def test_page_loads_with_its_images_and_no_console_errors(browser, served, page):
    _open(browser, served + page)
    images = browser.execute_script(
        "return Array.from(document.images).map(i => [i.getAttribute('src'), i.naturalWidth])")
    if page not in (API_PAGE, METHOD_PAGE):   # the pages with figures
        assert images, f"{page} shows no image"
    broken = [src for src, width in images if not width]
    assert not broken, f"{page}: images that did not load: {broken}"
    assert not _console_errors(browser), f"{page}: {_console_errors(browser)}"
    assert not _only_local_requests(browser, served), f"{page} fetched from outside the site"


@pytest.mark.parametrize("page", [METHOD_PAGE, API_PAGE])
def test_math_renders(browser, served, page):
    _open(browser, served + page)
    # MathJax replaces each formula by an mjx-container once it has typeset it
    _wait(browser, "return window.MathJax && document.querySelectorAll('mjx-container').length > 0")
    rendered = browser.execute_script("return document.querySelectorAll('mjx-container').length")
    errors = browser.execute_script("return document.querySelectorAll('mjx-merror, merror').length")
    assert rendered > 0 and errors == 0, (page, rendered, errors)
    assert not _console_errors(browser), f"{page}: {_console_errors(browser)}"


def test_search_finds_dare(browser, served):
    _open(browser, served + "search.html?q=dare")
    links = _wait(browser, "const r = document.querySelectorAll('#search-results li a');"
                           " return r.length ? Array.from(r).map(a => a.getAttribute('href')) : null", timeout=60)
    assert any("riccati" in link or "dare" in link for link in links), links
    assert not _console_errors(browser), _console_errors(browser)
