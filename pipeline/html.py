"""A small self-contained HTML report writer: sections, paragraphs, tables, PNG figures
embedded as base64 (one file, no external resources)."""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

from calib.utils.fileio import atomic_write_text

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1100px;
margin:2em auto;padding:0 1em;color:#222;line-height:1.45}
h1{border-bottom:2px solid #345}h2{margin-top:2em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;margin:.8em 0;font-size:.92em}
th,td{border:1px solid #ccc;padding:.25em .6em;text-align:right}
th{background:#eef2f6}td.l,th.l{text-align:left}
figure{margin:1em 0}figure img{max-width:100%;border:1px solid #ddd}
figcaption{font-size:.9em;color:#555}.warn{color:#a40}.ok{color:#070}
nav ul{columns:2}code{background:#f4f4f4;padding:0 .2em}
pre{white-space:pre-wrap;font-size:.85em;background:#f8f8f8;padding:.5em}
details summary{cursor:pointer;color:#345}
"""

# Marks the document once every embedded image has decoded, for the headless-browser test.
_CHECK_JS = """
window.addEventListener('load', function () {
  var imgs = Array.prototype.slice.call(document.images);
  var bad = imgs.filter(function (i) { return !(i.complete && i.naturalWidth > 0); });
  document.body.setAttribute('data-images', String(imgs.length));
  document.body.setAttribute('data-broken-images', String(bad.length));
});
"""


def esc(x) -> str:
    return html.escape(str(x))


def fmt(v, digits: int = 4) -> str:
    """Numbers with ``digits`` significant digits, everything else as text."""
    if isinstance(v, bool) or v is None:
        return "" if v is None else str(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if v != v:
            return "n/a"
        return f"{v:.{digits}g}"
    return str(v)


def png_data_uri(source) -> str:
    """``data:`` URI of a PNG given as a matplotlib figure, bytes, or a file path."""
    if hasattr(source, "savefig"):
        buf = io.BytesIO()
        source.savefig(buf, format="png", dpi=110, bbox_inches="tight")
        data = buf.getvalue()
    elif isinstance(source, bytes | bytearray):
        data = bytes(source)
    else:
        data = Path(source).read_bytes()
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")


class HtmlReport:
    """Build a report top to bottom, then :meth:`write` it atomically."""

    def __init__(self, title: str):
        self.title = title
        self._parts: list[str] = []
        self._toc: list[tuple[str, str]] = []

    def section(self, title: str) -> None:
        anchor = f"s{len(self._toc) + 1}"
        self._toc.append((anchor, title))
        self._parts.append(f'<h2 id="{anchor}">{esc(title)}</h2>')

    def paragraph(self, text: str, cls: str | None = None, raw: bool = False) -> None:
        body = text if raw else esc(text)
        self._parts.append(f'<p class="{cls}">{body}</p>' if cls else f"<p>{body}</p>")

    def bullets(self, items) -> None:
        self._parts.append("<ul>" + "".join(f"<li>{esc(i)}</li>" for i in items) + "</ul>")

    def table(self, header, rows, left_cols: int = 1, caption: str | None = None) -> None:
        h = "".join(
            f'<th class="l">{esc(c)}</th>' if i < left_cols else f"<th>{esc(c)}</th>"
            for i, c in enumerate(header)
        )
        body = []
        for r in rows:
            cells = "".join(
                f'<td class="l">{esc(fmt(c))}</td>' if i < left_cols else f"<td>{esc(fmt(c))}</td>"
                for i, c in enumerate(r)
            )
            body.append(f"<tr>{cells}</tr>")
        cap = f"<caption>{esc(caption)}</caption>" if caption else ""
        self._parts.append(f"<table>{cap}<thead><tr>{h}</tr></thead><tbody>{''.join(body)}"
                           "</tbody></table>")

    def details(self, summary: str, build) -> None:
        """A collapsible block: ``build()`` adds its content (tables, figures...)."""
        self._parts.append(f"<details><summary>{esc(summary)}</summary>")
        build()
        self._parts.append("</details>")

    def figure(self, source, caption: str = "") -> None:
        """Embed a PNG (matplotlib figure, bytes or path); figures are closed after use."""
        uri = png_data_uri(source)
        if hasattr(source, "savefig"):
            import matplotlib.pyplot as plt

            plt.close(source)
        self._parts.append(f'<figure><img alt="{esc(caption)}" src="{uri}">'
                           f"<figcaption>{esc(caption)}</figcaption></figure>")

    def html(self) -> str:
        toc = "".join(f'<li><a href="#{a}">{esc(t)}</a></li>' for a, t in self._toc)
        return (
            "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{esc(self.title)}</title><style>{_CSS}</style>"
            f"<script>{_CHECK_JS}</script></head><body>"
            f"<h1>{esc(self.title)}</h1><nav><ul>{toc}</ul></nav>"
            + "\n".join(self._parts)
            + "</body></html>\n"
        )

    def write(self, path) -> Path:
        return atomic_write_text(path, self.html())
