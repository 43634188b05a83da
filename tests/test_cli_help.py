"""The help of every command: each option explained, with its default.

The rules (issue 14 item 6), checked on every option of every subcommand's
parser:

- every argument has a help text; a flag's says what it turns on;
- an option that takes a value says ``(default: X)`` or ``(required)``; a
  required option says ``(required)``, one of a required group of options
  ``(one of …, … is required)``; a numeric default shown is the
  parser's own (generated from its one declaration, never re-typed);
- outputs: the primary output of a command (what the command is run for:
  the run folder of ``simulate``, the events of ``reconstruct``, the offsets
  of ``calibrate``, DST of ``convert``, the history CSV of ``history``, the
  figure folder of ``paper``, the page of ``report``) is required; every
  other output is optional, its help starts with "also write" and says
  ``(default: not written)``. ``demo`` and ``plan`` print their result;
- every line of a help, at a 100-column terminal, is at most 100 columns
  (argparse wraps the option texts; the raw descriptions are written so).
"""

from __future__ import annotations

import argparse

import pytest

from eascal.cli import COMMANDS, build_parser
from eascal.cli.arguments import show_default

#: Command → the dest of its primary output (None: it writes no file).
PRIMARY_OUTPUT = {"simulate": "output", "reconstruct": "output", "calibrate": "output",
                  "convert": "dst", "history": "output", "paper": "output", "report": "output",
                  "plan": None, "demo": None, "cache": None}

CHECKED = list(COMMANDS)


def _subparser(command: str) -> argparse.ArgumentParser:
    parser = build_parser(command)
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[command]


def _arguments(command: str):
    return [a for a in _subparser(command)._actions
            if not isinstance(a, (argparse._HelpAction, argparse._VersionAction))]


def _name(action) -> str:
    return "/".join(action.option_strings) or action.dest


def _is_output(action) -> bool:
    if not action.option_strings:
        return action.dest == "dst"      # other positionals are inputs (report's SUMMARY.json)
    return action.dest in ("output", "summary", "report", "jumps", "figures", "json") or \
        action.dest.endswith("_output")


def _one_required(command: str) -> set:
    """Dests of the options of a required mutually exclusive group (plan's
    --grid/--geometry/--array): each says which one is required."""
    return {a.dest for g in _subparser(command)._mutually_exclusive_groups if g.required
            for a in g._group_actions}


def test_every_command_has_its_output_rule():
    assert set(PRIMARY_OUTPUT) == set(COMMANDS)


@pytest.mark.parametrize("command", CHECKED)
def test_every_argument_has_a_help(command):
    missing = [_name(a) for a in _arguments(command) if not (a.help or "").strip()]
    assert not missing, f"{command}: no help for {missing}"


@pytest.mark.parametrize("command", CHECKED)
def test_every_value_option_states_its_default_or_required(command):
    faults = []
    for a in _arguments(command):
        if not a.option_strings or a.nargs == 0:
            continue  # positionals are required by their place; flags take no value
        text = " ".join((a.help or "").split())
        if a.required:
            if "(required)" not in text:
                faults.append(f"{_name(a)}: required but its help does not say '(required)'")
        elif a.dest in _one_required(command):
            if "is required)" not in text:
                faults.append(f"{_name(a)}: one of its group is required, and it does not say so")
        elif "(default: " not in text:
            faults.append(f"{_name(a)}: no '(default: X)'")
        default = a.default
        if isinstance(default, (int, float)) and not isinstance(default, bool) \
                and "%(default)" not in a.help \
                and f"(default: {show_default(default)}" not in text:
            faults.append(f"{_name(a)}: the help does not show the default "
                          f"{show_default(default)}")
    assert not faults, f"{command}: " + "; ".join(faults)


@pytest.mark.parametrize("command", CHECKED)
def test_outputs_primary_required_others_optional(command):
    faults = []
    for a in _arguments(command):
        if not _is_output(a):
            continue
        if a.dest == PRIMARY_OUTPUT[command]:
            if a.option_strings and not a.required:
                faults.append(f"{_name(a)}: the primary output is optional")
            continue
        text = " ".join((a.help or "").split())
        if a.required or not text.startswith("also write") \
                or "(default: not written)" not in text:
            faults.append(f"{_name(a)}: a further output must be optional, 'also write …', "
                          "'(default: not written)'")
    if PRIMARY_OUTPUT[command] is not None:
        assert PRIMARY_OUTPUT[command] in {a.dest for a in _arguments(command)}
    assert not faults, f"{command}: " + "; ".join(faults)


@pytest.mark.parametrize("command", CHECKED)
def test_help_fits_100_columns(command, monkeypatch):
    monkeypatch.setenv("COLUMNS", "100")
    wide = [line for line in _subparser(command).format_help().splitlines() if len(line) > 100]
    assert not wide, f"{command}: {len(wide)} help lines wider than 100 columns: {wide[0]!r}"


def test_top_level_help_fits_100_columns(monkeypatch):
    monkeypatch.setenv("COLUMNS", "100")
    assert max(len(line) for line in build_parser().format_help().splitlines()) <= 100


def test_start_default_reads_as_iso_time_regression_raw_ns_default():
    """``simulate --start`` showed its default as 1767225600000000000."""
    start = next(a for a in _arguments("simulate") if a.dest == "start")
    text = " ".join(start.help.split())
    assert "(default: 2026-01-01T00:00:00Z)" in text
    assert "1767225600000000000" not in text


def test_counts_in_help_have_thousands_separators_regression_plain_1000000():
    """``--events`` showed ``(default: 1000000)``, unlike the counts elsewhere."""
    for command in ("simulate", "paper", "demo"):
        events = next(a for a in _arguments(command) if a.dest == "events")
        assert "(default: 1,000,000" in " ".join(events.help.split()), command


def test_success_line_counts_have_separators_regression_plain_200000(tmp_path, capsys):
    """``simulate`` printed "2000 events, 200000 hits": counts in text carry
    thousands separators (eascal.textformat.count), as everywhere else."""
    from eascal.cli import main

    assert main(["simulate", "--output", str(tmp_path / "run"), "--events", "2000", "-q"]) == 0
    out = capsys.readouterr().out
    # The default grid has 10 × 10 units, each hit in every event.
    assert "simulated 2,000 events, 200,000 hits on 100 detectors in " in out, out
    assert "200000" not in out


def test_demo_table_gives_phi0_its_unit_regression_bare_phi0():
    """The demo table printed the CP's φ0 as a bare number."""
    import re

    from eascal.studies.demo import run_demo

    lines = []
    run_demo(n_events=2_000, out=lines.append)
    rows = [line for line in lines if line.startswith("Sec. 3.")]
    assert len(rows) == 3
    for row in rows:   # θ0 in mrad, φ0 in degrees, the floor and the time with their units
        assert len(re.findall(r"\d mrad +-?\d+(\.\d+)?°", row)) == 2, row
        assert re.search(r"\d ns +\d+\.\d+ ns ", row) and row.endswith(" s"), row


def _readme_commands():
    """Every ``eascal …`` line of README.md's code blocks, continuation lines
    joined; the synopsis (brackets, bars) and lines with shell variables
    are left out."""
    import re
    import shlex
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    commands = []
    for block in re.findall(r"^ *```\n(.*?)^ *```$", text, flags=re.S | re.M):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.split("  #")[0].strip().removeprefix("$ ")
            if not line.startswith("eascal ") or re.search(r"[\[|$]|\.\.\.|…", line):
                continue
            commands.append(shlex.split(line)[1:])
    return commands


@pytest.mark.parametrize("argv", _readme_commands(), ids=lambda argv: " ".join(argv)[:60])
def test_every_readme_command_parses(argv):
    """The README's commands name options that exist, with values of their
    types (argparse exits 2 otherwise)."""
    args = build_parser(argv[0]).parse_args(argv)
    assert args.run is not None


def test_the_readme_has_the_km2a_study_and_the_month_of_runs():
    commands = [" ".join(argv) for argv in _readme_commands()]
    assert any(c.startswith("simulate --output km2a/sim --array km2a") for c in commands)
    assert any(c.startswith("report km2a/summary.json --output") for c in commands)
    assert any(c.startswith("history day*/summary.json") for c in commands)


@pytest.mark.parametrize("command", CHECKED)
def test_helps_name_only_options_of_their_command(command):
    """An option a help names is one of the command's own, or is named with
    its command ("as simulate --realistic"). Regression: plan's --site
    said "default the date of --start", an option plan lacks."""
    import re

    own = {s for a in _arguments(command) for s in a.option_strings}
    others = "|".join(c for c in COMMANDS if c != command)
    faults = []
    for a in _arguments(command):
        text = " ".join((a.help or "").split())
        for m in re.finditer(r"(?<![\w-])--[a-z][a-z0-9-]*", text):
            before = text[:m.start()].rstrip()
            if m.group() in own or re.search(rf"\b({others})(['’]s)?$", before):
                continue
            faults.append(f"{_name(a)} names {m.group()}")
    assert not faults, f"{command}: " + "; ".join(faults)
