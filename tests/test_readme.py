"""The README and docs/: the quick start is what CI runs, every `workbench ...` command they
quote is one the parser takes, the cheap ones run, the links resolve, and the README stays
short."""

from __future__ import annotations

import contextlib
import io
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from workbench.assets import find_assets
from workbench.cli import build_parser, main
from workbench.files import PROJECT_DIR as PROJECT

README = (PROJECT / "README.md").read_text(encoding="utf-8")
DOCUMENTS = [PROJECT / "README.md", *sorted((PROJECT / "docs").glob("*.md"))]

SHELL_OPERATORS = {"&&", "||", "|", ";", "&", ">", ">>", "2>", "2>&1", "<"}
"""Where a quoted command ends (what follows is the shell's, or another command)."""
SAMPLE_VALUES = {"N": "1", "S": "1", "MB": "1", "N|auto": "auto"}
"""Placeholders of the synopses that must be numbers, given one (`--seeds N`)."""
VALUE_OF_ELLIPSIS = {"--stages": "grasp"}
"""An option whose value a synopsis writes as "..." (`[--stages ...]`)."""
CHEAP = {("robots",), ("recordings",), ("assets", "check"), ("--version",)}
"""Commands that read only (or write only into --dir): they are run, not just parsed."""


# ---------------------------------------------------------------------------- quoting


def quoted_commands(text: str) -> list[str]:
    """Every `workbench ...` command quoted in a markdown text: each line of a code block
    (with the indented lines that continue it) and each inline code span, its line breaks
    made spaces."""
    commands = []
    for block in re.findall(r"```[^\n]*\n(.*?)```", text, flags=re.DOTALL):
        lines: list[str] = []
        for line in block.splitlines():
            if lines and line.startswith((" ", "\t")) and line.strip().startswith("["):
                lines[-1] += " " + line.strip()  # a synopsis continued
            else:
                lines.append(line)
        commands += [_from_workbench(line) for line in lines if _from_workbench(line)]
    prose = re.sub(r"```.*?```", "", text, flags=re.DOTALL)
    for span in re.findall(r"`([^`]+)`", prose):
        command = _from_workbench(" ".join(span.split()))
        if command:
            commands.append(command)
    return commands


def _from_workbench(line: str) -> str:
    """The command from `workbench ` on, if the line runs one ("" otherwise)."""
    match = re.match(r"^\s*(?:\$ )?(?:.*&& )?(workbench(?: .*)?)$", line)
    if match is None or not re.match(r"workbench( |$)", match.group(1)):
        return ""
    return match.group(1).strip()


def invocations(command: str) -> list[list[str]]:
    """The argument lists a quoted command stands for: a synopsis's alternatives
    (`a | workbench b`) each, its brackets opened, its placeholders given values."""
    result = []
    for alternative in re.split(r"\s\|\s(?=workbench\b)", command):
        words = shlex.split(alternative.replace("[", " ").replace("]", " "))[1:]
        argv: list[str] = []
        for word in words:
            if word in SHELL_OPERATORS or word.startswith((">", "2>")):
                break
            if word == "...":
                if argv and argv[-1] in VALUE_OF_ELLIPSIS:
                    argv.append(VALUE_OF_ELLIPSIS[argv[-1]])
                continue
            word = word[:-3] if word.endswith("...") else word
            argv.append(SAMPLE_VALUES.get(word, word))
        result.append(argv)
    return result


def is_reference(argv: list[str]) -> bool:
    """A command named in prose without its arguments (`workbench bench`, `workbench cases
    random`): only its words, no option."""
    return all(re.fullmatch(r"[a-z_][a-z0-9_]*", word) for word in argv)


def parse_problem(argv: list[str]) -> str | None:
    """None when the real parser takes `argv`, else what it said. A reference is checked
    by asking for its help (which exits 0 only for a command that exists)."""
    parser = build_parser()
    asked = [*argv, "--help"] if argv and is_reference(argv) else argv
    said = io.StringIO()
    try:
        with contextlib.redirect_stderr(said), contextlib.redirect_stdout(io.StringIO()):
            parser.parse_args(asked)
    except SystemExit as stop:
        return None if stop.code in (0, None) else said.getvalue().strip() or f"exit {stop.code}"
    return None


def all_quoted() -> list[tuple[str, str, list[str]]]:
    """(document, command as quoted, argv) for every quoted command of every document."""
    return [
        (document.name, command, argv)
        for document in DOCUMENTS
        for command in quoted_commands(document.read_text(encoding="utf-8"))
        for argv in invocations(command)
    ]


# ---------------------------------------------------------------------------- the checks


def quick_start() -> list[str]:
    section = README.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```sh\n(.+?)\n```", section)


def test_quick_start_is_two_commands_and_ci_runs_the_test_one():
    commands = quick_start()
    assert len(commands) == 2
    install_and_serve, install_and_test = commands
    assert install_and_serve.endswith("workbench serve")
    ci = (PROJECT / ".ci" / "run").read_text(encoding="utf-8")
    assert install_and_test in ci.splitlines()


def test_the_quoting_finds_what_the_documents_quote():
    """The extraction itself: code blocks, synopses continued on indented lines, commands
    after `&&`, inline spans broken over lines, shell redirections cut off."""
    text = (
        "```sh\npython -m pip install . && workbench serve\n"
        "workbench run [SCENARIO] [--seed N]\n              [--json OUT]\n```\n"
        "Run `workbench bench --cases FILE\n--seeds N > out.txt`, or `workbench/cli`.\n"
    )
    commands = quoted_commands(text)
    assert commands == [
        "workbench serve",
        "workbench run [SCENARIO] [--seed N] [--json OUT]",
        "workbench bench --cases FILE --seeds N > out.txt",
    ]
    assert invocations(commands[1]) == [["run", "SCENARIO", "--seed", "1", "--json", "OUT"]]
    assert invocations(commands[2]) == [["bench", "--cases", "FILE", "--seeds", "1"]]
    assert invocations("workbench assets fetch [--dest DIR] | workbench assets check") == [
        ["assets", "fetch", "--dest", "DIR"],
        ["assets", "check"],
    ]


def test_the_parser_check_refuses_what_does_not_exist():
    """A planted option, command and value that the parser refuses are reported."""
    assert parse_problem(["run", "--no-such-option"]) is not None
    assert parse_problem(["no_such_command"]) is not None
    assert parse_problem(["bench", "--cases", "FILE", "--seeds", "0"]) is not None
    assert parse_problem(["run", "--seed", "3"]) is None
    assert parse_problem(["cases", "random"]) is None  # a reference: the command exists


def test_every_workbench_command_quoted_parses():
    quoted = all_quoted()
    assert len(quoted) > 50, "the documents quote many commands"
    documents = {document for document, _, _ in quoted}
    assert {"README.md", "command-line.md", "adding-a-robot.md"} <= documents
    problems = [
        f"{document}: {command!r} -> {argv}: {problem}"
        for document, command, argv in quoted
        if (problem := parse_problem(argv)) is not None
    ]
    assert not problems, "\n".join(problems)


def _cheap(argv: list[str]) -> bool:
    return any(tuple(argv[: len(words)]) == words for words in CHEAP)


@pytest.mark.usefixtures("assets_dir")
def test_the_cheap_commands_quoted_run(tmp_path, capsys):
    """Every quoted command that only reads runs and exits 0: `workbench robots`,
    `workbench assets check`, `workbench --version`, and `workbench recordings` on an
    empty folder of the test's (its `--dir`, whatever the document says). A placeholder
    `--assets DIR` is the model files' folder found here."""
    models = str(find_assets().root)
    ran = set()
    for document, command, argv in all_quoted():
        if not _cheap(argv) or parse_problem(argv) is not None:
            continue
        if argv[0] == "recordings":
            argv = _with_option(argv, "--dir", str(tmp_path))
        if "--assets" in argv and argv[argv.index("--assets") + 1].isupper():
            argv = _with_option(argv, "--assets", models)
        code = main(argv)
        output = capsys.readouterr()
        assert code == 0, (document, command, output.err)
        ran.add(argv[0])
    assert {"robots", "recordings", "--version"} <= ran, ran


def _with_option(argv: list[str], option: str, value: str) -> list[str]:
    """`argv` with `option` given `value` (replaced where it is given)."""
    if option in argv:
        index = argv.index(option)
        return [*argv[:index], option, value, *argv[index + 2 :]]
    return [*argv, option, value]


@pytest.mark.usefixtures("assets_dir")
def test_the_hooks_figure_is_drawn_by_its_example(tmp_path):
    """The docs' figure of the hooks and hand frames comes from `examples/draw_hooks.py`
    (in a process of its own, as quoted)."""
    out = tmp_path / "hooks.png"
    done = subprocess.run(
        [sys.executable, str(PROJECT / "examples" / "draw_hooks.py"), "--out", str(out)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert out.read_bytes().startswith(b"\x89PNG")
    assert (PROJECT / "assets" / "figures" / "frames" / "hooks.png").is_file()


def test_every_relative_link_stays_inside_the_repository():
    """The README's links and those of the documents it links (docs/), each relative to its
    own file, name files of the repository that exist."""
    for document in DOCUMENTS:
        text = document.read_text(encoding="utf-8")
        links = re.findall(r"\]\(([^)#][^)]*)\)", text)
        relative = [link.split("#")[0] for link in links if "://" not in link]
        assert relative or document.parent.name == "docs", "the README links files"
        for link in relative:
            target = (document.parent / link).resolve()
            assert target.is_relative_to(PROJECT) and target.exists(), (document.name, link)


def test_the_readme_links_every_document():
    linked = set(re.findall(r"\]\(docs/([^)#]+\.md)", README))
    assert linked == {path.name for path in (PROJECT / "docs").glob("*.md")}


def test_the_readme_reads_in_ten_minutes():
    assert len(README.splitlines()) <= 200


def test_documents_are_found():
    assert Path(PROJECT / "docs" / "architecture.md") in DOCUMENTS
