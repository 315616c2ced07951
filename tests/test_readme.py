"""The README stays true: its Python blocks (and those of the user guide it points to)
run and print what their comments say, its two commands are the ones CI runs, and every
link and image in it is absolute, points to the project's own URLs and reaches a file
that exists, so that it reads the same on the package index as in the repository."""

from __future__ import annotations

import contextlib
import io
import re
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
#: The user guide's pages that hold the README's former sections and their code.
GUIDE = ("overview.md", "guarantees.md", "formal.md", "learners.md", "results.md",
         "development.md")
PAGES = {"README.md": README} | {
    f"docs/{name}": (ROOT / "docs" / name).read_text(encoding="utf-8") for name in GUIDE}
BLOCKS = [(page, block) for page, text in PAGES.items()
          for block in re.findall(r"```python\n(.*?)```", text, flags=re.S)]

URLS = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]["urls"]
REPOSITORY = URLS["Repository"].rstrip("/")
DOCS = URLS["Documentation"]
#: The repository's files as GitHub serves them (images must be raw, not a page).
FILES = (f"{REPOSITORY}/blob/main/", f"{REPOSITORY}/tree/main/")
RAW = REPOSITORY.replace("https://github.com/", "https://raw.githubusercontent.com/") + "/main/"


def expected_output(block: str) -> list[str]:
    """The ``# ...`` comment of each ``print(...)`` line: what the line prints."""
    return [line.split("# ", 1)[1].strip() for line in block.splitlines()
            if line.startswith("print(") and "# " in line]


def test_there_are_blocks_to_check():
    assert any(page == "README.md" for page, _ in BLOCKS)
    assert len(BLOCKS) >= 6
    assert all(expected_output(block) for _, block in BLOCKS)


@pytest.mark.parametrize("index", range(len(BLOCKS)),
                         ids=[f"{page}-{i}" for i, (page, _) in enumerate(BLOCKS)])
def test_python_block_prints_what_it_says(index, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a block may write files (episode.gif)
    page, block = BLOCKS[index]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(block, f"{page} block {index}", "exec"), {"__name__": "readme"})
    assert out.getvalue().splitlines() == expected_output(block)


def test_the_test_command_is_what_ci_runs():
    commands = re.findall(r"```bash\n(.*?)\n```", README, flags=re.S)
    assert "pip install -e . && shieldkit reproduce cliff --out runs/cliff" in commands
    test_command = next(c for c in commands if "pytest" in c)
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    install, run = test_command.split(" && ")
    # CI runs the two halves as timed steps, in this order, spells pip as python -m pip
    # and installs within its lock (the only difference from the user's command).
    steps = [line for line in ci.splitlines() if line.startswith("step ")]
    assert install.startswith("pip install ")
    locked = install.replace("pip install ", "pip install -c .ci/constraints.txt ", 1)
    assert steps[0].endswith(f"python -m {locked}")
    assert steps[1].endswith(f" {run}")


def links(markdown: str) -> list[str]:
    """Every link and image target of a Markdown text, outside code."""
    text = re.sub(r"```.*?```", "", markdown, flags=re.S)
    text = re.sub(r"`[^`\n]*`", "code", text)  # a link's text may be code: keep the link
    inline = re.findall(r"\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)", text)
    defined = re.findall(r"^ {0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s+\"[^\"]*\")?\s*$", text,
                         flags=re.M)
    html = re.findall(r"(?:href|src)\s*=\s*[\"']([^\"']+)[\"']", text)
    auto = re.findall(r"<(https?://[^>\s]+)>", text)
    return inline + defined + html + auto


def test_links_are_found():
    # The parser sees each kind of Markdown link the README may use.
    sample = ("[a](https://x/1) ![b](https://x/2 \"t\") [c][d] `[not](a-link)`\n"
              "[d]: https://x/3\n<img src=\"https://x/4\"> <https://x/5>\n"
              "```\n[e](in-code)\n```\n")
    assert sorted(links(sample)) == [f"https://x/{i}" for i in range(1, 6)]
    found = links(README)
    assert len(found) >= 10 and any(url.startswith(RAW) for url in found)


def docs_page(path: str) -> Path | None:
    """The source of a page of the documentation site, from its address under DOCS."""
    page, _, _ = path.partition("#")
    if not page.endswith(".html"):
        return None
    stem = page.removesuffix(".html")
    if stem == "auto_examples/index":  # the gallery, generated from examples/
        return ROOT / "examples" / "GALLERY_HEADER.rst"
    for suffix in (".md", ".rst"):
        if (ROOT / "docs" / f"{stem}{suffix}").is_file():
            return ROOT / "docs" / f"{stem}{suffix}"
    return None


def anchors(page: Path) -> set[str]:
    """The section anchors of a Markdown page, as MyST writes them (``myst_heading_anchors``)."""
    text = re.sub(r"```.*?```", "", page.read_text(encoding="utf-8"), flags=re.S)
    headings = re.findall(r"^#{1,3} (.+?)\s*$", text, flags=re.M)
    slugs = set()
    for heading in headings:
        slug = re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")
        slugs.add(slug)
    return slugs


@pytest.mark.parametrize("url", sorted(set(links(README))))
def test_readme_link_is_absolute_and_reaches_the_project(url):
    assert re.match(r"https://", url), f"{url!r} is not an absolute https URL"
    homes = (*URLS.values(), RAW)
    assert url.startswith(homes), f"{url!r} is none of the project's URLs {homes}"
    image = url.startswith(RAW)
    if image or url.startswith(FILES):
        prefix = RAW if image else next(p for p in FILES if url.startswith(p))
        path = url.removeprefix(prefix).partition("#")[0]
        assert (ROOT / path).exists(), f"{url!r}: {path} is not in the repository"
    elif url.startswith(DOCS):
        path = url.removeprefix(DOCS)
        source = docs_page(path)
        assert source is not None, f"{url!r}: no documentation page docs/{path}"
        anchor = path.partition("#")[2]
        if anchor:
            assert source.suffix == ".md" and anchor in anchors(source), \
                f"{url!r}: no section #{anchor} in {source.relative_to(ROOT)}"


def test_readme_images_are_raw_files():
    # An image link to a GitHub page (blob/) would show as a broken image on the index.
    images = re.findall(r"!\[[^\]]*\]\(([^)\s]+)", README)
    references = dict(re.findall(r"^\[([^\]]+)\]:\s*(\S+)", README, flags=re.M))
    images += [references[name] for name in re.findall(r"!\[[^\]]*\]\[([^\]]+)\]", README)]
    assert images, "the README shows no picture"
    assert all(url.startswith(RAW) for url in images), images
