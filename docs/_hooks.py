"""Build helpers of the documentation (mkdocs.yml names this file twice).

* An mkdocs hook: guides listed in the nav (and in the index) that are not in docs/ are left
  out, so an optional guide (controllers.md) does not break the strict build; every other
  missing page still does.
* :class:`SphinxRoles`, a griffe extension: the docstrings use Sphinx roles
  (``:class:`~pdrbf_pin.model.ArmModel```); mkdocstrings shows them as code (``ArmModel``).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import griffe

#: Guides that may be absent (everything else in the nav must exist).
OPTIONAL = ("controllers.md",)
#: The index's placeholder for the list of guides.
GUIDES = "<!-- guides -->"
#: Title and one line per guide, in the index's order.
GUIDE_LINES = {
    "experiment-files.md": "every key of the experiment files: type, unit, default, example",
    "controllers.md": "the built-in control laws, the baselines, and writing your own",
    "paper-notes.md": "what the toolkit confirms, corrects and cannot reproduce of the paper",
}


def _present(name: str, docs_dir: str) -> bool:
    return (Path(docs_dir) / name).is_file()


def _prune(nav: Any, docs_dir: str) -> Any:
    if isinstance(nav, list):
        kept = [_prune(item, docs_dir) for item in nav]
        return [item for item in kept if item is not None]
    if isinstance(nav, dict):
        pruned = {key: _prune(value, docs_dir) for key, value in nav.items()}
        return {key: value for key, value in pruned.items() if value is not None} or None
    if isinstance(nav, str) and nav in OPTIONAL and not _present(nav, docs_dir):
        return None
    return nav


def on_config(config: Any) -> Any:
    config["nav"] = _prune(config["nav"], config["docs_dir"])
    return config


def on_page_markdown(markdown: str, page: Any, config: Any, files: Any) -> str:
    if GUIDES not in markdown:
        return markdown
    lines = [
        f"- [{_title(name)}]({name}): {text}"
        for name, text in GUIDE_LINES.items()
        if _present(name, config["docs_dir"])
    ]
    return markdown.replace(GUIDES, "\n".join(lines))


def _title(name: str) -> str:
    return name.removesuffix(".md").replace("-", " ").capitalize()


_ROLE = re.compile(r":(?:py:)?[a-z]+:`~?(?:[^`<]*<)?([^`>]*?)>?`")


def sphinx_to_markdown(text: str) -> str:
    """``:class:`~a.b.C``` → ```C```, ``:func:`a.b``` → ```a.b```."""

    def code(match: re.Match[str]) -> str:
        target = match.group(1)
        short = match.group(0).split("`", 1)[1].startswith("~")
        return f"`{target.rsplit('.', 1)[-1] if short else target}`"

    return _ROLE.sub(code, text)


_SECTION = re.compile(r"^(\s*)(Args|Arguments|Parameters|Attributes|Keyword Args):\s*$")
_GROUPED = re.compile(r"^(\s+)([A-Za-z_]\w*(?:\s*,\s*[A-Za-z_]\w*)+)(\s*\([^)]*\))?:(.*)$")


def split_grouped_entries(text: str) -> str:
    """The project's ``a, b: text`` entries of Args/Attributes sections as one entry per
    name (``a: text``, ``b: text``), the form Google-style parsers read."""
    lines = text.splitlines()
    out: list[str] = []
    index = 0
    section_indent: int | None = None
    while index < len(lines):
        line = lines[index]
        header = _SECTION.match(line)
        if header:
            section_indent = len(header.group(1))
            out.append(line)
            index += 1
            continue
        stripped = len(line) - len(line.lstrip())
        if section_indent is not None and line.strip() and stripped <= section_indent:
            section_indent = None
        grouped = _GROUPED.match(line) if section_indent is not None else None
        if grouped is None:
            out.append(line)
            index += 1
            continue
        indent = grouped.group(1)
        body = [grouped.group(4)]
        index += 1
        while index < len(lines) and (
            not lines[index].strip()
            or len(lines[index]) - len(lines[index].lstrip()) > len(indent)
        ):
            if not lines[index].strip():
                break
            body.append(lines[index])
            index += 1
        for name in grouped.group(2).split(","):
            out.append(f"{indent}{name.strip()}{grouped.group(3) or ''}:{body[0]}")
            out.extend(body[1:])
    return "\n".join(out)


class SphinxRoles(griffe.Extension):
    """Docstrings as mkdocstrings reads them: Sphinx roles shown as inline code, and the
    project's grouped ``a, b: text`` entries split into one entry per name."""

    def on_instance(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        if obj.docstring is not None:
            value = split_grouped_entries(obj.docstring.value)
            obj.docstring.value = sphinx_to_markdown(value)
