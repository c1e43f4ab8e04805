"""MkDocs hook: typeset the site's equations at build time, as MathML.

Why MathML at build time (and not MathJax or KaTeX in the browser): the site must
work offline (a cluster's login node, a laptop on a train), and a page that needs a
script from a CDN shows raw ``\\(...\\)`` LaTeX there. MathML is drawn by the browser
itself (Chromium/Edge >= 109, Firefox, Safari), so the built pages need no script,
no CSS and no font from anywhere; ``latex2mathml`` is pure Python (in the ``docs``
extra), and the pages work the same under ``mkdocs serve``, with instant navigation,
and for screen readers. Vendoring MathJax or KaTeX would mean shipping megabytes of
scripts and fonts with the site, and KaTeX server-side needs Node.

``pymdownx.arithmatex`` (generic mode) still finds the math in the Markdown (``$...$``,
``$$...$$``, ``\\(...\\)``, ``\\[...\\]``, with its rules for escapes and code) and wraps
it as ``<span class="arithmatex">\\(...\\)</span>`` or ``<div class="arithmatex">\\[...\\]
</div>``; this hook replaces the TeX inside each wrapper with MathML. It runs on every
page's HTML, so it also covers the docstrings that mkdocstrings renders into the API
reference pages. An equation that ``latex2mathml`` cannot convert (an error, or an
unknown command left as text) fails the build instead of reaching a page as raw TeX.
"""

from __future__ import annotations

import html
import re
import xml.etree.ElementTree as ET

from latex2mathml.converter import convert
from mkdocs.exceptions import PluginError

# arithmatex's generic output; the TeX inside is HTML-escaped, so it holds no "<".
_WRAPPED = re.compile(
    r'<(?P<tag>span|div) class="arithmatex">\s*(?P<open>\\\(|\\\[)(?P<tex>.*?)(?:\\\)|\\\])\s*</(?P=tag)>',
    re.S,
)
# latex2mathml keeps LaTeX's escaped specials inside \text{...} (e.g. "limit\_tol").
_TEXT_ARG = re.compile(r"\\text\{([^{}]*)\}")
_TEXT_ESCAPES = re.compile(r"\\([_%&#${}])")

MATHML_NS = "http://www.w3.org/1998/Math/MathML"
ET.register_namespace("", MATHML_NS)
_MO, _MI, _MN = (f"{{{MATHML_NS}}}{t}" for t in ("mo", "mi", "mn"))

# latex2mathml writes MathML 3; Chromium draws MathML Core, which lacks some of it.
# What is fixed below, so that the equations read as they would in TeX:
#  - named spaces ("negativethinmathspace", from \!) are not in Core: lengths instead;
_NAMED_SPACES = {
    "veryverythinmathspace": 1 / 18, "verythinmathspace": 2 / 18, "thinmathspace": 3 / 18,
    "mediummathspace": 4 / 18, "thickmathspace": 5 / 18, "verythickmathspace": 6 / 18,
    "veryverythickmathspace": 7 / 18,
}
#  - mathvariant="bold" (\mathbf) is ignored by Core: the bold letters of Unicode's
#    Mathematical Alphanumeric Symbols instead (another variant fails the build);
_BOLD = {**{chr(ord("A") + i): chr(0x1D400 + i) for i in range(26)},
         **{chr(ord("a") + i): chr(0x1D41A + i) for i in range(26)},
         **{chr(ord("0") + i): chr(0x1D7CE + i) for i in range(10)}}
#  - a sign after an operator or an opening bracket is unary (-n_z in (-n_z, n_x)): Core
#    takes any operator inside a row for a binary one, so it is marked form="prefix";
_SIGNS = {"\u2212", "+", "\u00b1", "\u2213"}
_CLOSING = {")", "]", "}", "|", "\u2016", "\u27e9", "\u232a"}
#  - |, ‖ and / are ordinary symbols in TeX (no space around them), operators in Core.
_ORDINARY = {"|", "\u2016", "/", "\u2215"}


def _fix(elem: ET.Element) -> None:
    for node in elem.iter():
        for key in ("width", "lspace", "rspace"):
            value = node.get(key, "")
            name = value.removeprefix("negative")
            if name in _NAMED_SPACES:
                sign = "-" if value.startswith("negative") else ""
                node.set(key, f"{sign}{_NAMED_SPACES[name]:.4f}em")
        variant = node.get("mathvariant")
        if variant == "bold" and node.tag in (_MI, _MN, _MO):
            node.text = "".join(_BOLD.get(c, c) for c in node.text or "")
            del node.attrib["mathvariant"]
        elif variant not in (None, "normal"):
            raise ValueError(f"mathvariant={variant!r} is not drawn by MathML Core (add it to {__name__})")
        if node.tag == _MO and (node.text or "").strip() in _ORDINARY and node.get("stretchy") != "true":
            node.set("lspace", "0")
            node.set("rspace", "0")
        previous = None
        for child in node:
            if (child.tag == _MO and (child.text or "").strip() in _SIGNS and previous is not None
                    and previous.tag == _MO and (previous.text or "").strip() not in _CLOSING):
                child.set("form", "prefix")
            previous = child


def tex_to_mathml(tex: str, display: bool) -> str:
    """MathML for one equation; `ValueError` when it cannot be converted faithfully."""
    tex = tex.strip()
    plain = _TEXT_ARG.sub(lambda m: r"\text{" + _TEXT_ESCAPES.sub(r"\1", m.group(1)) + "}", tex)
    try:
        out = convert(plain, display="block" if display else "inline")
    except Exception as exc:  # latex2mathml raises a variety of its own errors
        raise ValueError(f"latex2mathml cannot convert it ({type(exc).__name__}: {exc})") from exc
    root = ET.fromstring(out)
    left = [t for node in root.iter() for t in (node.text,) if t and "\\" in t]
    if left:
        raise ValueError(f"latex2mathml left TeX as text: {left}")
    _fix(root)
    # The TeX as alternative text, for copy and paste and for tools that skip MathML.
    root.set("alttext", tex)
    return ET.tostring(root, encoding="unicode")


def render_math(content: str, where: str = "") -> str:
    """`content` (a page's HTML) with every arithmatex equation as MathML."""

    def one(m: re.Match) -> str:
        tex = html.unescape(m.group("tex"))
        display = m.group("open") == "\\["
        try:
            mathml = tex_to_mathml(tex, display)
        except ValueError as exc:
            raise PluginError(f"{where}: equation {tex!r}: {exc}") from exc
        tag = m.group("tag")
        return f'<{tag} class="arithmatex">{mathml}</{tag}>'

    return _WRAPPED.sub(one, content)


def on_page_content(html_content, page, config, files):  # noqa: ARG001 (mkdocs' signature)
    return render_math(html_content, page.file.src_uri)
