"""``boxfish --help`` and ``boxfish COMMAND --help`` (issue 21, section 5, item 14): every
option of every subcommand says what it means and, where it has one, its default.

The help is the parser's own output, read back: each option's entry (the lines from its
name to the next option's), found by name. An option with a value of its own as default
must show ``default: VALUE``; one whose default is to go without (None) must say in
words what that default is; a flag (off unless given) needs only its meaning.
"""

from __future__ import annotations

import argparse
import re

import pytest

from console.cli import build_parser, main


def subparsers() -> dict[str, argparse.ArgumentParser]:
    """Every subcommand's parser, by name."""
    parser = build_parser()
    for action in parser._actions:  # noqa: SLF001 (argparse has no public walk)
        if isinstance(action, argparse._SubParsersAction):  # noqa: SLF001
            return dict(action.choices)
    raise AssertionError("boxfish has no subcommands")


def help_text(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """What ``boxfish *argv`` prints (it exits 0)."""
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 0, f"boxfish {' '.join(argv)} exited {e.value.code}"
    return capsys.readouterr().out


def entries(text: str) -> list[str]:
    """The entries of a help text's argument lists, each on one line."""
    out: list[str] = []
    for line in text.splitlines():
        if re.match(r"^  \S", line):  # an option's or argument's first line
            out.append(line.strip())
        elif re.match(r"^   +\S", line) and out:  # its help, continued
            out[-1] += " " + line.strip()
        elif not line.strip() or not line.startswith(" "):
            if out and not out[-1].endswith("\0"):
                out[-1] += "\0"  # the list ended: nothing more belongs to it
    return [e.rstrip("\0") for e in out]


def entry_of(action: argparse.Action, text: str) -> str:
    """``action``'s entry in the help ``text``."""
    if action.option_strings:
        names = ", ".join(action.option_strings)
        found = [e for e in entries(text) if e == names or e.startswith(names + " ")]
    else:
        name = action.metavar if isinstance(action.metavar, str) else action.dest
        found = [e for e in entries(text) if e.split()[0] == name]
    assert len(found) == 1, f"{action.option_strings or action.dest}: {found!r} in\n{text}"
    return " ".join(found[0].split())


def meaning(action: argparse.Action, entry: str) -> str:
    """What ``entry`` says beyond the option's own name and metavar."""
    head = " ".join(action.option_strings) or str(action.metavar or action.dest)
    words = entry.split()
    shown = set(head.replace(",", "").split())
    if action.metavar:
        shown.add(str(action.metavar))
    if action.choices:
        shown.add("{" + ",".join(map(str, action.choices)) + "}")
    return " ".join(w for w in words if w.rstrip(",") not in shown and w.upper() != w)


def check_entries(parser: argparse.ArgumentParser, text: str, where: str) -> list[str]:
    """Every way ``parser``'s help ``text`` falls short, one line each."""
    problems = []
    for action in parser._actions:  # noqa: SLF001
        if isinstance(action, argparse._HelpAction | argparse._SubParsersAction):  # noqa: SLF001
            continue
        name = "/".join(action.option_strings) or action.dest
        if not action.help or action.help == argparse.SUPPRESS:
            problems.append(f"{where} {name}: no help")
            continue
        entry = entry_of(action, text)
        if len(meaning(action, entry)) < 12:
            problems.append(f"{where} {name}: says nothing: {entry!r}")
        default = action.default
        takes_value = action.nargs != 0
        if not action.option_strings or action.required:
            continue  # given every time: no default
        if default is None or default == []:
            if takes_value and "default" not in entry:
                problems.append(f"{where} {name}: does not say what its default is: {entry!r}")
        elif default is not False and f"default: {default}" not in entry:
            problems.append(f"{where} {name}: does not show its default {default!r}: {entry!r}")
    return problems


def test_every_subcommand_is_listed_with_what_it_does(capsys: pytest.CaptureFixture[str]) -> None:
    text = help_text(["--help"], capsys)
    listed = " ".join(text.split())
    for name in subparsers():
        assert re.search(rf"\b{re.escape(name)} \S", listed), f"{name} not listed in\n{text}"
    assert check_entries(build_parser(), text, "boxfish") == []


@pytest.mark.parametrize("command", sorted(subparsers()))
def test_every_option_says_what_it_means_and_its_default(
    command: str, capsys: pytest.CaptureFixture[str]
) -> None:
    text = help_text([command, "--help"], capsys)
    assert check_entries(subparsers()[command], text, f"boxfish {command}") == []


def test_the_check_finds_an_option_without_help_or_default(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """The check itself: an option with no help, one that hides its default, and one
    that does not say what going without it means are each named."""
    from console.cli import DefaultsHelpFormatter

    p = argparse.ArgumentParser(prog="x", formatter_class=DefaultsHelpFormatter)
    p.add_argument("--bare", type=int, default=3)
    p.add_argument("--raw", type=int, default=4, help="how many rounds of the thing")
    p.add_argument("--silent", default=None, help="a file to write the thing to")
    p.add_argument("--said", default=None, help="a file to write it to (default: none)")
    p.add_argument("--flag", action="store_true", help="also time the other thing")
    problems = check_entries(p, p.format_help(), "x")
    assert [line.split(":")[0] for line in problems] == ["x --bare", "x --silent"], problems
    assert "default: 4" in " ".join(p.format_help().split())
