"""The documentation site works offline: built with ``mkdocs build --strict``, its pages
fetch nothing from the network, and in a real browser (headless Chromium, every host but
127.0.0.1 unreachable) their equations render (MathML made at build time by
docs/hooks/mathml.py, no raw ``\\(...\\)`` TeX left) and their figures load.

Needs mkdocs (the ``docs`` extra) and Chromium (Debian's ``chromium``); without them the
tests skip, except in CI (``CI=true``), where a missing one fails the run.
"""

from __future__ import annotations

import functools
import html
import http.server
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
IN_CI = os.environ.get("CI") == "true"
#: Chromium flags: nothing but 127.0.0.1 resolves, and anything else (an IP address
#: included) goes to a proxy where nothing listens.
OFFLINE = ["--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
           "--proxy-server=http://127.0.0.1:9"]
#: The page the issue saw broken, and that must stay checked whatever else changes.
MODEL_PAGE = "model/index.html"
#: What must not be left in the rendered text of a page (raw TeX, unrendered).
RAW_TEX = ("\\(", "\\)", "\\[", "\\]", "$$", "\\frac", "\\mathbf")


def _require(what: str, found: bool) -> None:
    if not found:
        if IN_CI:
            pytest.fail(f"{what} is needed by the docs tests and CI (CI=true) must have it")
        pytest.skip(f"{what} is not installed")


@pytest.fixture(scope="module")
def chromium() -> str:
    """The Chromium executable (looked for before the site is built)."""
    exe = next((shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome")
                if shutil.which(n)), None)
    _require("chromium (apt-get install chromium)", exe is not None)
    return exe


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """The site, built as CI builds it (``mkdocs build --strict``) into a fresh folder."""
    _require("mkdocs (pip install '.[docs]')", importlib.util.find_spec("mkdocs") is not None)
    _require("latex2mathml (pip install '.[docs]')", importlib.util.find_spec("latex2mathml") is not None)
    out = tmp_path_factory.mktemp("site")
    run = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--quiet",
                          "--site-dir", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, f"mkdocs build --strict failed:\n{run.stdout}\n{run.stderr}"
    assert (out / MODEL_PAGE).is_file()
    return out


def _pages(site: Path) -> list[str]:
    return sorted(str(p.relative_to(site)) for p in site.rglob("*.html"))


# ----- what the built files ask for: nothing from outside ---------------------------------

# A script, a stylesheet, a font, a preconnect or an image from another host.
_EXTERNAL = [
    re.compile(r"<(?:script|img|iframe|source|audio|video)\b[^>]*\bsrc=[\"']?(?:https?:)?//", re.I),
    re.compile(r"<link\b(?=[^>]*\brel=[\"']?(?:stylesheet|preconnect|preload|modulepreload|icon|dns-prefetch))"
               r"[^>]*\bhref=[\"']?(?:https?:)?//", re.I),
    re.compile(r"@import\s+(?:url\()?[\"']?(?:https?:)?//|url\(\s*[\"']?(?:https?:)?//", re.I),
]


def test_no_page_or_stylesheet_loads_anything_from_the_network(site):
    offenders = []
    for path in [*site.rglob("*.html"), *site.rglob("*.css")]:
        text = path.read_text(encoding="utf-8", errors="replace")
        for pattern in _EXTERNAL:
            offenders += [f"{path.relative_to(site)}: {m.group(0)[:120]}" for m in pattern.finditer(text)]
    assert not offenders, "the built site fetches from the network:\n" + "\n".join(offenders)


def test_every_equation_is_mathml_in_the_built_html(site):
    wrapped = re.compile(r'<(span|div) class="arithmatex">(.*?)</\1>', re.S)
    counts, raw = {}, []
    for page in _pages(site):
        for m in wrapped.finditer((site / page).read_text(encoding="utf-8")):
            counts[page] = counts.get(page, 0) + 1
            if not m.group(2).lstrip().startswith("<math"):
                raw.append(f"{page}: {html.unescape(m.group(2))[:100]}")
    assert not raw, "equations left as TeX:\n" + "\n".join(raw)
    assert counts.get(MODEL_PAGE, 0) > 50, counts  # the model page is mostly equations


# ----- in a real browser, offline ---------------------------------------------------------

# Loads each page in a same-origin iframe; the harness's load event waits for every
# iframe's, which waits for the page's images and scripts. Then it writes what the browser
# made of each page into <pre id="result">, for --dump-dom.
_HARNESS = """<!doctype html><meta charset="utf-8"><title>offline check</title>
<pre id="result">pending</pre>
{iframes}
<script>
window.addEventListener("load", () => {{
  const out = {{}};
  for (const f of document.querySelectorAll("iframe")) {{
    const w = f.contentWindow, d = f.contentDocument;
    const shown = e => !e.closest("details:not([open])");
    const maths = [...d.querySelectorAll("math")].filter(shown);
    out[f.dataset.page] = {{
      url: w.location.href,
      title: d.title,
      text: d.body.innerText,
      images: [...d.images].map(i => ({{src: i.currentSrc || i.src, complete: i.complete,
                                        width: i.naturalWidth, height: i.naturalHeight}})),
      math: maths.length,
      math_not_drawn: maths.filter(m => !/math/.test(w.getComputedStyle(m).display)
                                        || m.getBoundingClientRect().width <= 0)
                           .map(m => m.getAttribute("alttext")),
      wrappers_without_math: [...d.querySelectorAll(".arithmatex")]
                                 .filter(e => !e.querySelector("math")).map(e => e.textContent),
      resources: w.performance.getEntriesByType("resource").map(e => e.name),
    }};
  }}
  document.getElementById("result").textContent = JSON.stringify(out);
}});
</script>
"""


class _Handler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):  # quiet; the requests are kept instead
        pass

    def log_request(self, code="-", size="-"):
        self.server.requests.append((self.path, int(code) if str(code).isdigit() else code))


@pytest.fixture(scope="module")
def served(site):
    """``(base URL, requests)`` of a local HTTP server of the site on 127.0.0.1."""
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(_Handler, directory=str(site)))
    server.requests = []
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/", server.requests
    finally:
        server.shutdown()
        server.server_close()


def _browse(exe: str, site: Path, base: str, pages: list[str], tmp_path: Path) -> dict:
    iframes = "\n".join(f'<iframe data-page="{p}" src="/{p}" width="1200" height="900"></iframe>' for p in pages)
    (site / "offline-check.html").write_text(_HARNESS.format(iframes=iframes), encoding="utf-8")
    cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
           "--no-first-run", "--no-default-browser-check", "--disable-extensions",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={tmp_path / 'profile'}", *OFFLINE, "--window-size=1280,1000",
           "--dump-dom", base + "offline-check.html"]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    m = re.search(r'<pre id="result">(.*?)</pre>', run.stdout, re.S)
    assert run.returncode == 0 and m and m.group(1) != "pending", (
        f"chromium gave no result (exit {run.returncode}):\n{run.stdout[-2000:]}\n{run.stderr[-4000:]}")
    return json.loads(html.unescape(m.group(1)))


def test_pages_render_their_math_and_figures_offline_in_chromium(chromium, site, served, tmp_path):
    base, requests = served
    # The model page, and every page with an equation or a figure.
    pages = [p for p in _pages(site)
             if p == MODEL_PAGE or re.search(r'class="arithmatex"|<img\b', (site / p).read_text(encoding="utf-8"))]
    assert MODEL_PAGE in pages and len(pages) >= 5, pages
    result = _browse(chromium, site, base, pages, tmp_path)
    assert sorted(result) == sorted(pages)

    problems = []
    for page, r in sorted(result.items()):
        if not r["url"].endswith("/" + page.removesuffix("index.html")) and not r["url"].endswith(page):
            problems.append(f"{page}: loaded {r['url']} instead")
        if r["title"].startswith("404"):
            problems.append(f"{page}: not found")
        problems += [f"{page}: raw TeX {s!r} in the rendered text near "
                     f"{r['text'][max(0, r['text'].find(s) - 60):r['text'].find(s) + 60]!r}"
                     for s in RAW_TEX if s in r["text"]]
        problems += [f"{page}: equation not typeset: {t[:80]!r}" for t in r["wrappers_without_math"]]
        problems += [f"{page}: MathML not drawn by the browser: {t!r}" for t in r["math_not_drawn"]]
        problems += [f"{page}: figure did not load: {i['src']}" for i in r["images"]
                     if not (i["complete"] and i["width"] > 0 and i["height"] > 0)]
        problems += [f"{page}: fetched from outside: {u}" for u in r["resources"]
                     if not u.startswith(base)]
    assert not problems, "\n".join(problems)

    model = result[MODEL_PAGE]
    assert model["math"] > 50 and "Contact law" in model["text"], model["math"]
    assert sum(len(r["images"]) for r in result.values()) >= 3  # the figures were checked
    # Everything the pages asked of the server was there.
    # (304: the same asset again, from the browser's cache, for another page.)
    missing = sorted({(p, code) for p, code in requests if code not in (200, 304) and p not in ("/favicon.ico",)})
    assert not missing, f"requests the local server could not answer: {missing}"
