"""The one command-line convention, checked on every subcommand's real parser.

Each command in ``trasse.cli.COMMANDS`` is built exactly as ``trasse`` builds it
(``configure_command``: the module's ``configure`` plus the common flags), then walked: the main
output is ``-o/--output`` (older spellings only as hidden aliases), ``--json`` is a flag that
prints to stdout (never takes a file), ``-q/--quiet`` and ``-v/--verbose`` exist, and the help
ends with an "examples:" block whose lines are ``trasse <command> …`` invocations that the
parser itself accepts.
"""

from __future__ import annotations

import argparse
import shlex

import pytest

from trasse.cli import COMMANDS, configure_command, leaf_parsers, main

#: commands whose job is to write one main output (file or folder), and the leaf that does
MAIN_OUTPUT = {"record": "record", "recover": "recover", "decode": "decode",
               "export": "export", "import": "import", "match": "match",
               "simulate": "simulate", "eval": "eval", "demo": "demo",
               "map": "map profile", "batch": "batch match"}
#: spellings of an output flag that the convention retires (kept hidden for old scripts)
RETIRED = ("--out", "--report")


def _parser(name: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=f"trasse {name}")
    configure_command(name, parser)
    return parser


def _leaves(name: str) -> list[argparse.ArgumentParser]:
    return leaf_parsers(_parser(name))


def _example_commands(block: str) -> list[str]:
    """The commands of an examples block: its least-indented lines (a trailing backslash
    joins the next line); deeper-indented lines explain the one above."""
    rows = [line for line in block.splitlines() if line.strip()]
    base = min((len(r) - len(r.lstrip()) for r in rows), default=0)
    commands: list[str] = []
    joining = False
    for row in rows:
        if joining:
            commands[-1] = commands[-1][:-1] + " " + row.strip()
        elif len(row) - len(row.lstrip()) == base:
            commands.append(row.strip())
        else:
            continue
        joining = commands[-1].endswith("\\")
    return commands


def _visible(action: argparse.Action) -> bool:
    return action.help is not argparse.SUPPRESS


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_quiet_and_verbose_everywhere(name: str) -> None:
    for leaf in _leaves(name):
        opts = leaf._option_string_actions
        assert opts.get("-q") is not None and opts["-q"] is opts.get("--quiet"), leaf.prog
        assert opts.get("-v") is not None and opts["-v"] is opts.get("--verbose"), leaf.prog
        assert opts["-q"].nargs == 0 and opts["-v"].nargs == 0, leaf.prog


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_json_is_a_flag_for_stdout(name: str) -> None:
    for leaf in _leaves(name):
        action = leaf._option_string_actions.get("--json")
        if action is not None:  # a file form would be --json-out FILE
            assert action.nargs == 0, f"{leaf.prog}: --json must not take a value"


@pytest.mark.parametrize("name", sorted(set(MAIN_OUTPUT) & set(COMMANDS)))
def test_main_output_is_dash_o(name: str) -> None:
    leaves = {leaf.prog: leaf for leaf in _leaves(name)}
    leaf = leaves[f"trasse {MAIN_OUTPUT[name]}"]
    opts = leaf._option_string_actions
    assert opts.get("-o") is not None and opts["-o"] is opts.get("--output"), leaf.prog


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_retired_output_spellings_are_hidden_aliases(name: str) -> None:
    for leaf in _leaves(name):
        for flag in RETIRED:
            action = leaf._option_string_actions.get(flag)
            if action is None:
                continue
            assert not _visible(action), f"{leaf.prog}: {flag} should be a hidden alias"
            assert action.dest == leaf._option_string_actions["--output"].dest


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_help_ends_with_examples_the_parser_accepts(name: str) -> None:
    for leaf in _leaves(name):
        epilog = leaf.epilog or ""
        _head, sep, block = epilog.rpartition("examples:\n")
        assert sep, f"{leaf.prog}: --help has no examples block at its end"
        commands = _example_commands(block)
        ours = [line for line in commands if line == leaf.prog
                or line.startswith(f"{leaf.prog} ")]
        assert ours, f"{leaf.prog}: no example starts with '{leaf.prog}'"
        for line in ours:
            words = shlex.split(line.split("|")[0], comments=True)[len(leaf.prog.split()):]
            try:
                leaf.parse_args(words)
            except SystemExit as exc:  # pragma: no cover - the message is the failure
                pytest.fail(f"{leaf.prog}: example {line!r} does not parse ({exc})")
        assert leaf.formatter_class is argparse.RawDescriptionHelpFormatter or issubclass(
            leaf.formatter_class, argparse.RawDescriptionHelpFormatter)


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_help_prints_the_examples(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    """What a user sees: ``trasse CMD --help`` exits 0 and its last lines are examples."""
    with pytest.raises(SystemExit) as exc:
        main([name, "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out.rstrip()
    _head, sep, block = text.rpartition("\nexamples:\n")
    assert sep, f"trasse {name} --help: no examples"
    assert all(line.startswith(" ") for line in block.splitlines() if line.strip()), (
        f"trasse {name} --help: something other than examples follows them")
    assert f"  trasse {name}" in block


def test_old_output_spellings_still_parse() -> None:
    args = _parser("eval").parse_args(["--report", "somewhere"])
    assert str(args.output) == "somewhere"
    args = _parser("demo").parse_args(["--out", "there"])
    assert str(args.output) == "there"
    args = _parser("match").parse_args(["x.mcap", "--map", "m.osm", "--quiet"])
    assert args.quiet is True


def test_verbose_sets_logging(tmp_path) -> None:
    """-v raises the root logger to INFO, -vv to DEBUG, -q lowers it to ERROR (one place:
    trasse/cli.py), for a command that runs to completion."""
    import logging

    from vehicle.town import write_town

    town = write_town(tmp_path / "town.osm")
    for flags, level in ((["-vv"], logging.DEBUG), (["-v"], logging.INFO),
                         (["-q"], logging.ERROR), ([], logging.WARNING)):
        assert main(["map", "info", str(town), "--json", *flags]) == 0
        assert logging.getLogger().level == level, flags
