"""The documentation's relative links and images point at files that exist, and its text
speaks of the software, not of how it was made.

Pure Python (no rmi_gym wheel needed): run alone with
``python3 -m pytest python/tests/test_docs_links.py -q -p no:cacheprovider``.
"""

from __future__ import annotations

import re
from pathlib import Path
from urllib.parse import unquote

REPO = Path(__file__).resolve().parents[2]

# [text](target) and ![alt](target); the target may be <angle-bracketed> and may carry a
# "title" after it. Reference definitions: `[label]: target` at the start of a line.
INLINE_LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\[\]]*\])*\]\(\s*(<[^>]*>|[^)\s]+)(?:\s+\"[^\"]*\")?\s*\)")
REFERENCE_DEF = re.compile(r"^\s{0,3}\[[^\]]+\]:\s*(<[^>]*>|\S+)", re.MULTILINE)
FENCE = re.compile(r"^\s*(```|~~~)")
INLINE_CODE = re.compile(r"`+[^`]*`+")
EXTERNAL = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*:")  # http:, https:, mailto:, ...

FORBIDDEN = re.compile(
    r"this session|session's|stop [0-9]|this checkout|the issue|by hand|paused", re.IGNORECASE
)


def documentation_files() -> list[Path]:
    """README.md, CHANGELOG.md and every Markdown page under docs/."""
    files = [REPO / "README.md", REPO / "CHANGELOG.md"]
    files += sorted((REPO / "docs").rglob("*.md"))
    return [f for f in files if f.is_file()]


def prose(text: str) -> str:
    """The text outside fenced code blocks and inline code spans (links in code are examples)."""
    out, fenced = [], False
    for line in text.splitlines():
        if FENCE.match(line):
            fenced = not fenced
            out.append("")
            continue
        out.append("" if fenced else INLINE_CODE.sub("", line))
    return "\n".join(out)


def link_targets(text: str) -> list[str]:
    """Every link and image target of a Markdown text, in order."""
    body = prose(text)
    found = [m.group(1) for m in INLINE_LINK.finditer(body)]
    found += [m.group(1) for m in REFERENCE_DEF.finditer(body)]
    return [t[1:-1] if t.startswith("<") and t.endswith(">") else t for t in found]


def dead_links(text: str, base: Path) -> list[str]:
    """The relative targets of `text` (a Markdown file in folder `base`) that do not exist.

    External links (any scheme) and pure `#anchor` links are left out; for `file#anchor`
    the file is checked.
    """
    dead = []
    for target in link_targets(text):
        if EXTERNAL.match(target) or target.startswith("#"):
            continue
        path = unquote(target.split("#", 1)[0].split("?", 1)[0])
        if not path:
            continue
        resolved = (REPO / path.lstrip("/")) if path.startswith("/") else (base / path)
        if not resolved.exists():
            dead.append(target)
    return dead


def test_every_relative_link_and_image_exists():
    files = documentation_files()
    assert (REPO / "README.md") in files, f"README.md not found under {REPO}"
    problems = []
    checked = 0
    for f in files:
        text = f.read_text(encoding="utf-8")
        checked += len(link_targets(text))
        for target in dead_links(text, f.parent):
            problems.append(f"{f.relative_to(REPO)}: {target}")
    assert checked > 0, "no links found: is the parser reading the files?"
    assert not problems, "dead links:\n" + "\n".join(problems)


def test_the_checker_reports_a_dead_link(tmp_path):
    """Control: a made-up dead link is reported; live ones, anchors and URLs are not."""
    (tmp_path / "there.md").write_text("# There\n", encoding="utf-8")
    (tmp_path / "img.png").write_bytes(b"")
    text = (
        "See [a page](there.md), [its section](there.md#there), ![a figure](img.png),\n"
        "[an anchor](#here), [a site](https://example.org/x.md), [mail](mailto:a@b.c),\n"
        "`[in code](nowhere-in-code.md)` and [a dead one](no/such/page.md#part).\n"
        "```\n[in a fence](nowhere-in-fence.md)\n```\n"
        "![a missing figure](missing.png \"title\")\n"
    )
    assert dead_links(text, tmp_path) == ["no/such/page.md#part", "missing.png"]


def test_no_wording_about_how_the_software_was_made():
    hits = []
    for f in documentation_files():
        for n, line in enumerate(f.read_text(encoding="utf-8").splitlines(), 1):
            m = FORBIDDEN.search(line)
            if m:
                hits.append(f"{f.relative_to(REPO)}:{n}: {m.group(0)!r}")
    assert not hits, "wording about how the software was made:\n" + "\n".join(hits)


def test_the_wording_check_can_fail():
    """Control: the pattern finds each phrase it is meant to find."""
    for phrase in ["This session", "the session's", "stop 4", "this checkout", "The issue",
                   "by hand", "paused"]:
        assert FORBIDDEN.search(f"a line with {phrase} in it"), phrase
    assert not FORBIDDEN.search("ONNX Runtime's Session runs each step")
