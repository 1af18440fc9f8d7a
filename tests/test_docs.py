"""The README and docs/ stay true to the tree and the CLI (issue 24 item 4), fast and with no graph:

- every relative link in README.md and docs/*.md resolves: the file exists, and for `file#anchor`
  (or `#anchor`) the heading exists as GitHub renders anchors;
- every `uwarm SUBCOMMAND` the docs show (in code spans and fenced blocks) is a real subcommand whose
  `--help` parses, run in-process through uwarm_tools.cli.main, and every `--option` shown with it
  is one that subcommand's help lists;
- the README is a five-minute read: at most 250 lines."""

from __future__ import annotations

import contextlib
import io
import re
from functools import cache
from pathlib import Path

import pytest
from uwarm_tools.cli import main

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
README_MAX_LINES = 250
# Subcommands with subcommands of their own: `uwarm bag info`, `uwarm experiment sweep`.
NESTED = {"bag": ("info", "recover"), "experiment": ("sweep", "robustness", "tune")}
# Their options are another program's (`uwarm run PKG EXE --ros-args ...`).
OPTIONS_NOT_CHECKED = {"run"}

FENCE = re.compile(r"^ {0,3}(`{3,}|~{3,})")
CODE_SPAN = re.compile(r"(?<!`)(`+)(?!`)(.+?)(?<!`)\1(?!`)", re.S)
LINK = re.compile(r"!?\[(?:[^\]\[]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
HEADING = re.compile(r"^ {0,3}(#{1,6})\s+(.*?)\s*#*\s*$")
COMMAND = re.compile(r"(?<![\w/.$-])uwarm\s+([a-z][a-z0-9-]*)(.*)")


def split_code(text: str) -> tuple[str, list[str]]:
    """The page's prose (fenced blocks blanked, code spans kept) and its fenced blocks' contents."""
    prose, blocks, block, fence = [], [], [], None
    for line in text.split("\n"):
        m = FENCE.match(line)
        if fence is None and m:
            fence = m.group(1)
            block = []
            prose.append("")
        elif fence is not None:
            if m and m.group(1)[0] == fence[0] and len(m.group(1)) >= len(fence) and not line.strip()[len(m.group(1)):]:
                blocks.append("\n".join(block))
                fence = None
            else:
                block.append(line)
            prose.append("")
        else:
            prose.append(line)
    return "\n".join(prose), blocks


def slug(heading: str) -> str:
    """A heading's anchor as GitHub makes it (github-slugger): the rendered text, lower case,
    punctuation but '-' and '_' dropped, each space a '-'."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link renders as its text
    text = re.sub(r"<[^>]+>", "", text).replace("`", "").replace("*", "")
    return re.sub(r"[^\w\- ]", "", text.lower()).replace(" ", "-")


@cache
def anchors(page: Path) -> frozenset[str]:
    prose, _ = split_code(page.read_text())
    seen: dict[str, int] = {}
    out = set()
    for line in prose.split("\n"):
        m = HEADING.match(line)
        if m:
            base = slug(m.group(2))
            n = seen.get(base, 0)
            seen[base] = n + 1
            out.add(base if n == 0 else f"{base}-{n}")
    return frozenset(out)


def links(page: Path) -> list[str]:
    prose, _ = split_code(page.read_text())
    prose = CODE_SPAN.sub(lambda m: " " * len(m.group(0)), prose)  # a link in a code span is text
    return [m.group(1) for m in LINK.finditer(prose)]


def _shown(path: Path) -> str:
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def broken_links(page: Path) -> list[str]:
    bad = []
    for target in links(page):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.I):  # https:, mailto:, ...
            continue
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            bad.append(f"{target}: no file {_shown(dest)}")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            bad.append(f"{target}: no heading #{anchor} in {_shown(dest)}")
    return bad


def shown_commands(page: Path) -> list[tuple[str, str]]:
    """(subcommand, the rest of its line) for every `uwarm SUB` in a code span or a fenced block."""
    prose, blocks = split_code(page.read_text())
    code = [m.group(2) for m in CODE_SPAN.finditer(prose)]
    code += [line for block in blocks for line in block.split("\n")]
    found = []
    for text in code:
        text = " ".join(text.split())  # a code span may wrap across lines
        for m in COMMAND.finditer(text):
            found.append((m.group(1), m.group(2)))
    return found


def _own_part(rest: str) -> str:
    """What follows `uwarm SUB` up to where another command or a comment starts: a `|`, `;` or `&&`
    outside brackets (`[--recover | --take-over]` stays), a `#`, or the next `uwarm`."""
    depth, out = 0, []
    for i, ch in enumerate(rest):
        depth += ch in "[({"
        depth -= ch in "])}"
        if depth <= 0 and (ch in "|;#" or rest.startswith("&&", i) or re.match(r"\s+uwarm\s", rest[i:])):
            break
        out.append(ch)
    return "".join(out)


@cache
def help_text(argv: tuple[str, ...]) -> tuple[int, str]:
    """`uwarm ARGV --help`, in-process: its exit code and what it printed."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
        try:
            code = main([*argv, "--help"])
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
    return int(code or 0), out.getvalue()


def command_problems(sub: str, rest: str) -> list[str]:
    argv = [sub]
    words = rest.split()
    if sub in NESTED and words and re.fullmatch(r"[a-z][a-z0-9_-]*", words[0]):
        if words[0] not in NESTED[sub]:
            return [f"uwarm {sub} {words[0]}: not a subcommand of uwarm {sub} ({', '.join(NESTED[sub])})"]
        argv.append(words[0])
    code, text = help_text(tuple(argv))
    name = " ".join(argv)
    if code != 0 or not text.startswith(f"usage: uwarm {name}"):
        return [f"uwarm {name} --help: exit {code}: {text.strip().splitlines()[-1] if text.strip() else ''}"]
    if sub in OPTIONS_NOT_CHECKED:
        return []
    known = set(re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", text))
    shown = set(re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", _own_part(rest)))
    return [f"uwarm {name}: {opt} is not in its --help" for opt in sorted(shown - known)]


def test_readme_is_a_five_minute_read() -> None:
    lines = len((ROOT / "README.md").read_text().splitlines())
    assert lines <= README_MAX_LINES, f"README.md has {lines} lines; at most {README_MAX_LINES}: move the rest to docs/"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves(page: Path) -> None:
    bad = broken_links(page)
    assert not bad, "broken links:\n" + "\n".join(bad)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_uwarm_command_shown_is_real(page: Path) -> None:
    problems = sorted({p for sub, rest in shown_commands(page) for p in command_problems(sub, rest)})
    assert not problems, "\n".join(problems)


def test_the_docs_show_every_subcommand() -> None:
    """The README's command table lists every subcommand the CLI has, so a new one is documented."""
    code, text = help_text(())
    choices = re.search(r"\{([a-z,-]+)\}", text).group(1).split(",")
    shown = {sub for sub, _ in shown_commands(ROOT / "README.md")}
    assert code == 0 and choices, text
    missing = sorted(set(choices) - shown)
    assert not missing, f"subcommands missing from the README's command table: {missing}"


# ----------------------------------------------------------------------------- the checks check
def test_the_checks_catch_a_broken_link_an_anchor_and_an_unknown_subcommand(tmp_path: Path) -> None:
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "a.md").write_text("# A page\n\n## The `uwarm` command (no `ros2` CLI)\n\n## Stops: held\n"
                                            "\n## Stops: held\n")
    page = tmp_path / "README.md"
    page.write_text("[ok](docs/a.md) [ok](docs/a.md#the-uwarm-command-no-ros2-cli) [ok](docs/a.md#stops-held-1)\n"
                    "[ok](#top) [gone](docs/b.md) [no anchor](docs/a.md#stops) [web](https://example.com/x)\n"
                    "`[not a link](nowhere.md)`\n\n# top\n\n```bash\n# a comment, not a heading\n"
                    "uwarm launch sim --engage   # fine\nuwarm lanch sim\nuwarm bag frob\nuwarm launch sim --nope\n"
                    "uwarm arm [--recover | --take-over] | disarm [--off]\n```\n\n`uwarm status`, `uwarm\nbag info`\n")
    bad = broken_links(page)
    assert len(bad) == 2, bad
    assert bad[0].startswith("docs/b.md: no file") and bad[1].startswith("docs/a.md#stops: no heading #stops in")
    problems = sorted({p for sub, rest in shown_commands(page) for p in command_problems(sub, rest)})
    assert len(problems) == 3, problems
    assert problems[0].startswith("uwarm bag frob: not a subcommand")
    assert problems[1].startswith("uwarm lanch --help: exit 2")
    assert problems[2] == "uwarm launch: --nope is not in its --help"
    assert {sub for sub, _ in shown_commands(page)} == {"launch", "lanch", "bag", "arm", "status"}
