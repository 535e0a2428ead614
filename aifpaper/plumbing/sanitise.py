"""Sanitising what a notebook puts into the book: its Markdown and HTML outputs through nh3's allow-list.

The book promises no script and nothing fetched from the network. A notebook's Markdown and its HTML outputs
are the user's, so they pass through `fragment` (nh3, the Rust ammonia sanitiser) before they reach a page:
tags from an allow-list (text, lists, tables, figures, code), attributes from one, links with http(s),
mailto or a relative target, images only as data URIs or relative paths. `page` then strips from the whole
page whatever must never be there whoever wrote it: script, iframe, object, embed and base elements, event
handler attributes and javascript: URLs.
"""

from __future__ import annotations

import re

import nh3

TAGS = set(nh3.ALLOWED_TAGS) - {"area", "map"}
"""The elements a notebook's Markdown or HTML output may keep (nh3's defaults but image maps)."""
ATTRIBUTES = {
    "*": {"class", "id", "title", "lang", "dir", "align"},
    "a": {"href", "name"},
    "img": {"src", "alt", "width", "height"},
    "td": {"colspan", "rowspan", "align", "valign"},
    "th": {"colspan", "rowspan", "align", "valign", "scope"},
    "col": {"span"},
    "colgroup": {"span"},
    "ol": {"start", "type"},
}
"""The attributes each element may keep ("*": every element)."""
SCHEMES = {"http", "https", "mailto", "data"}
"""URL schemes a link or an image may use (data only for an image: see _attribute)."""

_SCHEME = re.compile(r"^\s*([a-zA-Z][a-zA-Z0-9+.-]*):")


def _relative(url: str) -> bool:
    """A URL into the book's own folder: no scheme, not protocol-relative (//host) nor absolute (/path)."""
    return not _SCHEME.match(url) and not url.strip().startswith(("/", "\\"))


def _attribute(tag: str, name: str, value: str) -> str | None:
    """Keep an image's src only as a data: image or a relative path (nothing is fetched), a data: URL nowhere
    else."""
    if tag == "img" and name == "src":
        return value if value.strip().lower().startswith("data:image/") or _relative(value) else None
    if name == "href" and value.strip().lower().startswith("data:"):
        return None
    return value


def fragment(html: str) -> str:
    """A notebook's Markdown (rendered) or HTML output, sanitised: see the module docstring."""
    return nh3.clean(
        html, tags=TAGS, attributes=ATTRIBUTES, attribute_filter=_attribute, url_schemes=SCHEMES,
        link_rel="noopener noreferrer",
    )  # fmt: skip


NEVER = ("script", "iframe", "frame", "frameset", "object", "embed", "base", "applet", "foreignobject")
"""Elements removed from a whole page, whoever wrote them."""


def page(soup) -> None:
    """Strip from a parsed page (BeautifulSoup) every NEVER element, every on* attribute and every
    javascript: / vbscript: URL, in place."""
    for el in soup.find_all(lambda t: t.name and t.name.lower() in NEVER):
        el.decompose()
    for el in soup.find_all(True):
        for name in list(el.attrs):
            value = el.attrs[name]
            text = " ".join(value) if isinstance(value, list) else str(value)
            bad_url = re.sub(r"\s+", "", text).lower().startswith(("javascript:", "vbscript:"))
            if name.lower().startswith("on") or (bad_url and name.lower() in ("href", "src", "action", "xlink:href")):
                del el.attrs[name]
