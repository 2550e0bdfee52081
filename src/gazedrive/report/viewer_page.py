"""The episode viewer page (filled in by :mod:`.viewer`): its template, style and scripts put together.

The template (page.html), the style (viewer.css) and the scripts (guard.js, viewer.js) are
package data in ``viewer_assets/``, read as they are and put into the page unchanged.

The page reports on itself in ``<div id="status">``: ``data-ready`` once the first frame is
drawn, ``data-errors`` / ``data-error-messages`` for script errors, failed images and
``console.error`` calls, ``data-canvas-nonblank`` when the frame canvas shows more than one
colour and ``data-trace-pixels`` for the ink on the trace canvas. A headless browser's
``--dump-dom`` reads these, which is how the tests check that the page really renders.
``#frame=N`` in the address opens it at recorded frame N.
"""

from __future__ import annotations

import html
import json
import re
from importlib import resources
from typing import Any


def _asset(name: str) -> str:
    path = resources.files("gazedrive.report") / "viewer_assets" / name
    return path.read_text(encoding="utf-8")


def render_page(title: str, subtitle: str, meta_html: str, payload: dict[str, Any]) -> str:
    """The whole page; ``meta_html`` is already escaped table rows."""
    # "</" inside a script element would end it early; JSON allows "<\\/" for the same text.
    data = json.dumps(payload, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
    parts = {
        "__STYLE__": _asset("viewer.css"),
        # Runs first, so that errors anywhere later (even parsing the data) are counted.
        "__GUARD__": _asset("guard.js"),
        "__TITLE__": html.escape(title),
        "__SUBTITLE__": html.escape(subtitle),
        "__NFRAMES__": str(len(payload["shown"])),
        "__META__": meta_html,
        "__SCRIPT__": _asset("viewer.js"),
        "__DATA__": data,
    }
    # One pass: text put in (a path, the data) is never searched for markers again.
    return re.sub("|".join(parts), lambda m: parts[m.group(0)], _asset("page.html"))
