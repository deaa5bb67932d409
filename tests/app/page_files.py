"""The files the teleop page loads, found the way a browser finds them: from index.html's scripts
and stylesheets, then every ES module's imports (static, re-exports and dynamic) and every
stylesheet's @import, recursively. A file added to the page is found without naming it here."""

from __future__ import annotations

import posixpath
import re
from html.parser import HTMLParser
from pathlib import Path

#: The page's own package directory in this checkout.
FRONTEND = Path(__file__).resolve().parents[2] / "frontend_assets"

_JS_IMPORTS = (
    # import x from "./a.js"; import { a,\n b } from "./a.js"; import "./a.js"
    re.compile(r"""\bimport\s*(?:[\w$*{}\s,]+?\s*from\s*)?["']([^"']+)["']""", re.S),
    # export { a } from "./a.js"; export * from "./a.js"
    re.compile(r"""\bexport\s*(?:\*|\{[^}]*\})\s*(?:as\s+[\w$]+\s*)?from\s*["']([^"']+)["']""", re.S),
    # import("./a.js")
    re.compile(r"""\bimport\(\s*["']([^"']+)["']\s*\)"""),
)
_CSS_IMPORT = re.compile(r"""@import\s+(?:url\()?\s*["']?([^"')\s;]+)""")
#: Link relations that make the browser fetch the file.
_LINK_RELS = {"stylesheet", "modulepreload", "preload", "icon"}


class _Refs(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.refs: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        named = {key: value or "" for key, value in attrs}
        if tag == "script" and named.get("src"):
            self.refs.append(named["src"])
        elif tag == "link" and named.get("href") and _LINK_RELS & set(named.get("rel", "").lower().split()):
            self.refs.append(named["href"])


def _local(ref: str, referrer: str) -> str | None:
    """The file `ref` names, relative to the page's directory; None for another server's URL."""
    if re.match(r"^[a-z][a-z0-9+.-]*:", ref, re.I) or ref.startswith("//"):
        return None
    ref = ref.split("#", 1)[0].split("?", 1)[0]
    path = ref.lstrip("/") if ref.startswith("/") else posixpath.join(posixpath.dirname(referrer), ref)
    return posixpath.normpath(path)


def references(name: str, text: str) -> list[str]:
    """The page's files that file `name` (relative to the page directory) makes the browser load."""
    if name.endswith(".html"):
        parser = _Refs()
        parser.feed(text)
        refs = parser.refs
    elif name.endswith(".js"):
        refs = [match for pattern in _JS_IMPORTS for match in pattern.findall(text)]
    elif name.endswith(".css"):
        refs = _CSS_IMPORT.findall(text)
    else:
        refs = []
    return [path for path in (_local(ref, name) for ref in refs) if path is not None]


def page_files(root: Path = FRONTEND) -> dict[str, str]:
    """Every file the page loads from `root`, starting at index.html: {path: the file that names
    it} (index.html names itself). FileNotFoundError names a file that is referred to and absent."""
    found = {"index.html": "index.html"}
    pending = ["index.html"]
    while pending:
        name = pending.pop()
        path = root / name
        if not path.is_file():
            raise FileNotFoundError(f"{found[name]} loads {name}, which is not in {root}")
        for ref in references(name, path.read_text(encoding="utf-8")):
            if ref not in found:
                found[ref] = name
                pending.append(ref)
    return found
