"""A Markdown report as one self-contained HTML page: tables styled, figures inlined.

The page stands alone: it needs no network and no neighbouring file. Every ``<img>`` whose
source is a local PNG is embedded as a ``data:`` URI; headings get ids (``## Glossary`` →
``#glossary``) for in-page links; a link that would leave the page (to a run's ``README.md``,
say) is written as its text and target in code instead, since it would break once the page is
copied alone.
"""

from __future__ import annotations

import base64
import html
import re
from pathlib import Path

STYLE = """
body { font: 15px/1.5 system-ui, sans-serif; max-width: 60rem; margin: 2rem auto;
       padding: 0 1rem; color: #1b1b1b; }
table { border-collapse: collapse; margin: 0.8rem 0; font-size: 13px; }
th, td { border: 1px solid #ccc; padding: 0.2rem 0.5rem; }
th { background: #f2f2f2; }
td:nth-child(n+3) { text-align: right; font-variant-numeric: tabular-nums; }
img { max-width: 100%; }
code { background: #f4f4f4; padding: 0 0.2rem; }
"""
_IMAGE = re.compile(r'<img alt="([^"]*)" src="([^":]+\.png)"\s*/?>')
_LINK = re.compile(r'<a href="([^"#][^"]*)">(.*?)</a>', re.DOTALL)


def _inline(match: re.Match[str], folder: Path) -> str:
    alt, source = match.group(1), match.group(2)
    path = folder / source
    if not path.is_file():
        return match.group(0)
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<img alt="{alt}" src="data:image/png;base64,{data}" />'


def markdown_page(text: str, folder: str | Path, *, title: str) -> str:
    """``text`` (Markdown, with tables) as a standalone page: PNGs under ``folder`` inlined,
    links off the page written out as text."""
    import markdown

    body = markdown.markdown(text, extensions=["tables", "toc"], output_format="html")
    body = _IMAGE.sub(lambda match: _inline(match, Path(folder)), body)
    body = _LINK.sub(lambda match: f"{match.group(2)} (<code>{match.group(1)}</code>)", body)
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f"<title>{html.escape(title)}</title>\n<style>{STYLE}</style>\n</head>\n"
        f"<body>\n{body}\n</body>\n</html>\n"
    )
