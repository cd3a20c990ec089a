"""The project's documentation: every ``docs/...`` reference resolves, and nothing points outside the project.

A reference is ``docs/<file>.md`` or ``docs/<file>.md#<anchor>`` anywhere in
the code, the help texts, the bundled files and the READMEs, or a relative
link ``<file>.md#<anchor>`` between the pages of ``docs/``. Anchors are
GitHub's: the heading in lower case, punctuation dropped, spaces as hyphens.
"""
import re
import subprocess
from pathlib import Path

import pytest

from scenarios.cli.main import _parser
from scenarios.output import fmu_reference

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
TEXT_SUFFIXES = (".py", ".md", ".toml", ".c", ".h", ".txt", ".cfg")
REFERENCE = re.compile(r"docs/([\w-]+\.md)(?:#([\w-]+))?")
LINK = re.compile(r"\]\((?!https?:)([\w-]+\.md)?(?:#([\w-]+))?\)")

#: Phrases that point outside the project (a steering repository, issues, notes, the
#: machine the work was done on) or at a method file that is not the project's own.
OUTSIDE = [
    (re.compile(r"steering", re.I), "a steering repository"),
    (re.compile(r"\bissue\s+#?\d+", re.I), "an issue number"),
    (re.compile(r"\b(the|this|an?|plant|that)\s+issue\b", re.I), "an issue"),
    (re.compile(r"\bissue'?s?\s+(note|bar|asks)", re.I), "an issue's note"),
    (re.compile(r"\bthe\s+note\b", re.I), "a note"),
    (re.compile(r"\.\./shared|\bshared/docs|/work/", re.I), "a path outside the repository"),
    (re.compile(r"\bthis\s+(shared\s+)?machine\b", re.I), "the machine the work was done on"),
    (re.compile(r"(?<!docs/)(?<!\]\()(?<![\w/-])method\.md"), "method.md outside docs/"),  # ](x): a link in docs/
]


def project_files():
    """The repository's tracked text files (this test excluded: it spells the phrases out)."""
    listed = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return [ROOT / name for name in listed.split()
            if name.endswith(TEXT_SUFFIXES) and name != "tests/test_docs.py" and (ROOT / name).is_file()]


def anchors(page):
    """The GitHub anchors of a Markdown page's headings."""
    found = set()
    for line in page.read_text(encoding="utf-8").splitlines():
        heading = re.match(r"#{1,6}\s+(.*)", line)
        if heading:
            text = re.sub(r"[^\w\s-]", "", heading.group(1).strip().lower())
            found.add(re.sub(r"\s", "-", text))
    return found


def help_texts():
    """The ``--help`` text of the command and of every subcommand."""
    parser = _parser()
    texts = [parser.format_help()]
    for action in parser._subparsers._group_actions:
        texts += [sub.format_help() for sub in action.choices.values()]
    return texts


def broken(references, pages):
    """``(reference, why)`` for each ``(file, anchor)`` that does not resolve."""
    out = []
    for name, anchor in references:
        page = DOCS / name
        if not page.is_file():
            out.append((f"docs/{name}", "no such page"))
        elif anchor and anchor not in pages.setdefault(name, anchors(page)):
            out.append((f"docs/{name}#{anchor}", "no such heading"))
    return out


def test_docs_has_the_pages_the_project_refers_to():
    for name in ("method.md", "scenarios.md", "fmus.md", "timing.md", "cli.md", "architecture.md"):
        assert (DOCS / name).is_file(), name


def test_anchors_follow_githubs_rules(tmp_path):
    page = tmp_path / "x.md"
    page.write_text("# Top\n## The controller's sample and hold\n### Choosing the gains\n")
    assert anchors(page) == {"top", "the-controllers-sample-and-hold", "choosing-the-gains"}


def test_every_docs_reference_in_the_project_resolves():
    references, pages = [], {}
    for path in project_files():
        for match in REFERENCE.finditer(path.read_text(encoding="utf-8", errors="replace")):
            references.append(match.groups())
    assert len(references) > 30  # the code does cite the documentation
    assert broken(references, pages) == []


def test_every_link_between_the_docs_pages_resolves():
    pages, problems = {}, []
    for page in sorted(DOCS.glob("*.md")):
        for name, anchor in LINK.findall(page.read_text(encoding="utf-8")):
            problems += [(page.name, *p) for p in broken([(name or page.name, anchor or None)], pages)]
    assert problems == []


def test_every_docs_reference_in_the_help_resolves():
    references = [m.groups() for text in help_texts() for m in REFERENCE.finditer(" ".join(text.split()))]
    assert references  # identify's and design's help cite the method
    assert broken(references, {}) == []


def test_a_missing_page_or_heading_is_found():
    assert broken([("method.md", "no-such-heading"), ("nothing.md", None), ("method.md", "stability")], {}) == [
        ("docs/method.md#no-such-heading", "no such heading"), ("docs/nothing.md", "no such page")]


@pytest.mark.parametrize("text, what", [
    ("see docs/method.md in the steering repository", "a steering repository"),
    ("Before issue 7 it took 47 us", "an issue number"),
    ("the plant issue's bar", "an issue"),
    ("measured in the issue note", "an issue"),
    ("on this shared machine", "the machine the work was done on"),
    ("(method.md section 3)", "method.md outside docs/"),
    ("../shared/docs/tool-facts.md", "a path outside the repository"),
])
def test_the_outside_reference_check_finds_each_kind(text, what):
    assert what in [why for pattern, why in OUTSIDE if pattern.search(text)]


def test_nothing_in_the_project_points_outside_it():
    found = []
    for path in project_files():
        for number, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
            found += [f"{path.relative_to(ROOT)}:{number}: {why}: {line.strip()}"
                      for pattern, why in OUTSIDE if pattern.search(line)]
    assert found == []


def test_the_help_points_nowhere_outside_the_project():
    assert [why for text in help_texts() for pattern, why in OUTSIDE if pattern.search(text)] == []


def test_the_fmu_reference_is_generated_from_the_declarations():
    assert fmu_reference.PATH.read_text(encoding="utf-8") == fmu_reference.render(), \
        "docs/fmus.md is stale: run python -m scenarios.output.fmu_reference"


def test_the_mode_table_is_generated_from_the_registry():
    text = fmu_reference.METHOD_PATH.read_text(encoding="utf-8")
    assert text == fmu_reference.render_method(text), \
        "the mode table of docs/method.md is stale: run python -m scenarios.output.fmu_reference"
    with pytest.raises(ValueError, match="marker lines"):
        fmu_reference.render_method(text.replace(fmu_reference.MODE_TABLE_END, ""))
