"""The README's quick start is what CI runs, and the commands it quotes exist."""

from __future__ import annotations

import re

from workbench.cli import build_parser
from workbench.files import PROJECT_DIR as PROJECT

README = (PROJECT / "README.md").read_text(encoding="utf-8")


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


def test_every_workbench_command_quoted_exists():
    parser = build_parser()
    commands = parser._subparsers._group_actions[0].choices
    text = "\n".join(
        [README, *(d.read_text(encoding="utf-8") for d in (PROJECT / "docs").glob("*.md"))]
    )
    quoted = set(re.findall(r"^workbench (\w+)", text, flags=re.MULTILINE))
    quoted |= set(re.findall(r"`workbench (\w+)", text))
    assert quoted and quoted <= set(commands), quoted - set(commands)


def test_every_relative_link_stays_inside_the_repository():
    """The README's links and those of the documents it links (docs/), each relative to its
    own file, name files of the repository that exist."""
    for document in [PROJECT / "README.md", *sorted((PROJECT / "docs").glob("*.md"))]:
        text = document.read_text(encoding="utf-8")
        links = re.findall(r"\]\(([^)#][^)]*)\)", text)
        relative = [link.split("#")[0] for link in links if "://" not in link]
        assert relative or document.parent.name == "docs", "the README links files"
        for link in relative:
            target = (document.parent / link).resolve()
            assert target.is_relative_to(PROJECT) and target.exists(), (document.name, link)


def test_the_readme_reads_in_ten_minutes():
    assert len(README.splitlines()) <= 200
