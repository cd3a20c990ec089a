"""The project's documentation: every ``docs/...`` reference resolves, and README.md is short and starts with its set-up.

A reference is ``docs/<file>.md`` or ``docs/<file>.md#<anchor>`` anywhere in
the code, the help texts, the bundled files and the READMEs, or a relative
link ``<file>.md#<anchor>`` between the pages of ``docs/``. Anchors are
GitHub's: the heading in lower case, punctuation dropped, spaces as hyphens.

README.md is for users: at most :data:`README_LINES` lines, and before its first
section exactly two set-up commands, the first installing the package and running
the paper's experiment, the second the test command that ``.ci/run`` runs.
"""
from pathlib import Path
import re
import subprocess

import pytest

from servo_cosim.scenarios.cli.main import _parser
from servo_cosim.scenarios.output import fmu_reference

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
TEXT_SUFFIXES = (".py", ".md", ".toml", ".c", ".h", ".txt", ".cfg")
REFERENCE = re.compile(r"docs/([\w-]+\.md)(?:#([\w-]+))?")
#: A reference to a heading of one of the project's READMEs: ``README.md#<anchor>``, ``benchmarks/README.md#<anchor>``.
README_REFERENCE = re.compile(r"((?:[\w.-]+/)*README\.md)#([\w-]+)")
LINK = re.compile(r"\]\((?!https?:)([\w-]+\.md)?(?:#([\w-]+))?\)")
README_LINES = 200
#: A set-up command in README.md: an indented code line that starts with ``pip install``.
SETUP = re.compile(r"^ {4}(pip install .*)$", re.M)


def project_files():
    """The repository's tracked text files (this test excluded: it spells out broken references on purpose)."""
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


def broken_readme_references(text):
    """``reference`` for each ``README.md#anchor`` in ``text`` whose README or heading does not exist."""
    out = []
    for name, anchor in README_REFERENCE.findall(text):
        page = ROOT / name
        if not page.is_file() or anchor not in anchors(page):
            out.append(f"{name}#{anchor}")
    return out


def test_every_readme_heading_the_project_refers_to_exists():
    found = [f"{path.relative_to(ROOT)}: {reference}" for path in project_files()
             for reference in broken_readme_references(path.read_text(encoding="utf-8", errors="replace"))]
    assert found == []


def test_a_missing_readme_heading_is_found():
    assert broken_readme_references("see README.md#the-commands and README.md#scenario-tests, "
                                    "benchmarks/README.md#mutation-testing, nothing/README.md#x") == [
        "README.md#scenario-tests", "nothing/README.md#x"]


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


def test_the_fmu_reference_is_generated_from_the_declarations():
    assert fmu_reference.PATH.read_text(encoding="utf-8") == fmu_reference.render(), \
        "docs/fmus.md is stale: run python -m servo_cosim.scenarios.output.fmu_reference"


def setup_commands(readme):
    """The set-up commands of a README's text before its first ``## `` section."""
    return SETUP.findall(readme.split("\n## ", 1)[0])


def ci_test_command():
    """The command line of ``.ci/run`` that runs the tests."""
    lines = (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    commands = [line.strip() for line in lines if "pytest" in line and not line.lstrip().startswith("#")]
    assert len(commands) == 1, commands
    return commands[0]


def test_the_readme_is_at_most_200_lines():
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    assert len(lines) <= README_LINES, f"README.md has {len(lines)} lines: move details to docs/ or benchmarks/"


def test_the_readme_starts_with_its_two_setup_commands_the_second_what_ci_runs():
    commands = setup_commands((ROOT / "README.md").read_text(encoding="utf-8"))
    assert len(commands) == 2, commands
    install_and_run, install_and_test = commands
    assert install_and_run.startswith("pip install -e . && servo-cosim run "), install_and_run
    assert install_and_test == ci_test_command()
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    assert lines.index(f"    {install_and_test}") < 30  # near the top: before a reader scrolls


def test_the_setup_check_finds_a_third_command_and_a_test_command_ci_does_not_run():
    readme = ("# x\n\n    pip install -e . && servo-cosim run paper\n\n    pip install -e \".[test]\" && pytest -x\n"
              "\n    pip install tqdm\n\n## Later\n\n    pip install -e \".[mutation]\"\n")
    commands = setup_commands(readme)
    assert commands == ["pip install -e . && servo-cosim run paper", 'pip install -e ".[test]" && pytest -x',
                        "pip install tqdm"]  # the one after the first section is not a set-up command
    assert commands[1] != ci_test_command()
def test_the_mode_table_is_generated_from_the_registry():
    text = fmu_reference.METHOD_PATH.read_text(encoding="utf-8")
    assert text == fmu_reference.render_method(text), \
        "the mode table of docs/method.md is stale: run python -m servo_cosim.scenarios.output.fmu_reference"
    with pytest.raises(ValueError, match="marker lines"):
        fmu_reference.render_method(text.replace(fmu_reference.MODE_TABLE_END, ""))
