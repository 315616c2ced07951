"""The built documentation renders its docstrings: no markup shows through as text.

Usage: ``python .ci/check_html.py docs/_build/html`` (after the Sphinx build). It reads
every page and reports, with the page and a snippet of the rendered text:

- literal double backquotes in the rendered text (an inline literal reST did not parse:
  ````x````  glued to a word, or inside bold text, which reST cannot nest);
- bogus entries of a numpydoc field list (Parameters, Attributes, Returns, ...): numpydoc
  reads every unindented line of such a section as a new entry, so a prose paragraph
  left at the section's indentation becomes a bold "parameter". In the HTML that is a
  ``<dt>`` of the field list whose ``<strong>`` name is not an identifier (or a list
  of them, ``x, y``, or ``*args``), or, in Returns, Yields and Raises, whose type is a
  sentence (it ends with a full stop);
- raw Markdown in a docstring (``## Description`` headings, ``|---|`` table rules), which
  reST renders as plain text.

Code blocks (``<pre>``), scripts and styles are not read: code may hold any characters.
Exit status 1 if anything is found, 0 otherwise.
"""

from __future__ import annotations

import re
import sys
from html.parser import HTMLParser
from pathlib import Path

#: numpydoc sections rendered as a field list of named (or typed) entries.
ENTRY_SECTIONS = {"Parameters", "Other Parameters", "Attributes", "Returns", "Yields",
                  "Receives", "Raises", "Warns", "Warnings"}
#: Sections whose entries may have no name, only a type (``ndarray of shape (n,)``).
TYPED_SECTIONS = {"Returns", "Yields", "Receives", "Raises", "Warns", "Warnings"}
IDENTIFIER = re.compile(r"\*{0,2}[A-Za-z_][A-Za-z0-9_.]*")
#: Elements whose text is not rendered prose.
SKIPPED = {"pre", "script", "style", "template", "svg"}
#: Elements after which the rendered text starts a new line.
BLOCKS = {"p", "li", "dt", "dd", "td", "th", "h1", "h2", "h3", "h4", "h5", "h6", "div",
          "section", "tr", "table", "dl", "ul", "ol", "blockquote", "figcaption",
          "caption", "br"}
RAW_MARKDOWN = re.compile(r"^(#{2,6} \S|\|?\s*:?-{3,}:?\s*\|)")


class Page(HTMLParser):
    """The rendered text of one page, line by line, and its field-list entries."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.lines: list[str] = [""]
        self.skipping = 0
        # Field lists: a stack of open <dl> elements, each with what it is; the current
        # field name (<dt class="field-...">) and the entry being read.
        self.dls: list[str] = []
        self.field: str | None = None
        self.reading: str | None = None  # "field", "entry" or None
        self.entry: dict[str, str] = {}
        self.entries: list[tuple[str, dict[str, str]]] = []
        self.strong = 0
        self.classifier = 0

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        classes = (dict(attrs).get("class") or "").split()
        if tag in SKIPPED:
            self.skipping += 1
        if tag in BLOCKS:
            self.lines.append("")
        if tag == "dl":
            parent = self.dls[-1] if self.dls else ""
            kind = "fields" if "field-list" in classes else (
                "entries" if parent == "field-body" else "other")
            self.dls.append(kind)
        elif tag == "dt" and self.dls:
            if self.dls[-1] == "fields":
                self.reading, self.field = "field", ""
            elif self.dls[-1] == "entries" and self.field in ENTRY_SECTIONS:
                self.reading, self.entry = "entry", {"name": "", "type": "", "text": ""}
        elif tag == "dd" and self.dls and self.dls[-1] == "fields":
            self.dls.append("field-body")  # the body of one field: its <dl> holds the entries
        elif tag == "strong":
            self.strong += 1
        elif tag == "span" and "classifier" in classes:
            self.classifier += 1
        elif tag == "span" and "colon" in classes and self.reading == "field":
            self.reading = None  # "Parameters<span class="colon">:</span>"

    def handle_endtag(self, tag: str) -> None:
        if tag in SKIPPED:
            self.skipping = max(0, self.skipping - 1)
        if tag in BLOCKS:
            self.lines.append("")
        if tag == "dl" and self.dls:
            self.dls.pop()
        elif tag == "dd" and self.dls and self.dls[-1] == "field-body":
            self.dls.pop()
        elif tag == "dt":
            if self.reading == "entry":
                self.entries.append((self.field or "", self.entry))
            if self.reading in ("field", "entry"):
                self.reading = None
        elif tag == "strong":
            self.strong = max(0, self.strong - 1)
        elif tag == "span" and self.classifier:
            self.classifier -= 1

    def handle_data(self, data: str) -> None:
        if self.skipping:
            return
        self.lines[-1] += data
        if self.reading == "field":
            self.field = ((self.field or "") + data).strip()
        elif self.reading == "entry":
            key = "name" if self.strong and not self.classifier else (
                "type" if self.classifier else "text")
            self.entry[key] += data


def bogus(section: str, entry: dict[str, str]) -> str | None:
    """Why a field-list entry is not a real one, or None."""
    name, text = entry["name"].strip(), entry["text"].strip()
    if not name and section not in TYPED_SECTIONS:
        name = text  # an attribute documented elsewhere is named by a link, not in bold
    if name:
        parts = [part.strip() for part in name.split(",")]
        if not all(IDENTIFIER.fullmatch(part) for part in parts):
            return f"{section} entry named {name!r} (not an identifier: a prose paragraph?)"
    elif text.endswith("."):
        return f"{section} entry typed {text!r} (a sentence: a prose paragraph?)"
    return None


def snippet(line: str, index: int, width: int = 70) -> str:
    start = max(0, index - width // 2)
    text = line[start:start + width].strip()
    return ("..." if start else "") + text + ("..." if start + width < len(line) else "")


def check_page(path: Path) -> list[str]:
    page = Page()
    page.feed(path.read_text(encoding="utf-8"))
    page.close()
    problems = []
    for line in (" ".join(raw.split()) for raw in page.lines):
        if "``" in line:
            problems.append(f"literal double backquotes: {snippet(line, line.index('``'))}")
        if RAW_MARKDOWN.match(line):
            problems.append(f"raw Markdown: {snippet(line, 0)}")
    for section, entry in page.entries:
        reason = bogus(section, entry)
        if reason:
            problems.append(reason[:200])
    return problems


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: python .ci/check_html.py DOCS_BUILD_HTML_DIR", file=sys.stderr)
        return 2
    root = Path(argv[0])
    pages = sorted(p for p in root.rglob("*.html")
                   if not p.relative_to(root).parts[0].startswith("_"))
    if not pages:
        print(f"{root}: no HTML pages (build the documentation first)", file=sys.stderr)
        return 2
    found = 0
    for path in pages:
        for problem in check_page(path):
            print(f"{path.relative_to(root)}: {problem}")
            found += 1
    if found:
        print(f"{found} rendering problems in {len(pages)} pages", file=sys.stderr)
        return 1
    print(f"{len(pages)} pages: no literal double backquotes, bogus field-list entries "
          f"or raw Markdown")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
