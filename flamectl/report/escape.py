"""One escaper per output format, for every value that comes from an input file.

Frame ids, camera names, labels, trial reasons and paths come from files anyone may have written;
a shared report must show them as text, never as markup, tags or links.

- :func:`escape_html`: HTML text and attribute values.
- :func:`escape_md`: Markdown (CommonMark/GFM) inline text, table cells included.
- :func:`md_link_target`: a file name as a relative link target under a folder.

(The terminal's rich markup has its own escaper in the CLI layer, the only one that knows rich.)
"""

from __future__ import annotations

import html
import re
import string
from urllib.parse import quote

_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f]")
_MD_PUNCT = re.compile("([" + re.escape(string.punctuation) + "])")


def escape_html(value: object) -> str:
    """``value`` as HTML text: ``& < > " '`` become entities (safe in attributes too)."""
    return html.escape(str(value), quote=True)


def escape_md(value: object) -> str:
    """``value`` as one line of literal Markdown text.

    Control characters become spaces and whitespace runs one space (a line break or leading
    spaces would start a new block); every ASCII punctuation character is backslash-escaped,
    which CommonMark guarantees to be literal: no tag, link, emphasis, code span, entity or
    table-cell break survives.
    """
    text = " ".join(_CONTROL.sub(" ", str(value)).split())
    return _MD_PUNCT.sub(r"\\\1", text)


def md_link_target(folder: str, name: str) -> str:
    """``folder/name`` with ``name`` percent-encoded: always a relative path, never a scheme."""
    return f"{folder}/{quote(name, safe='')}"
