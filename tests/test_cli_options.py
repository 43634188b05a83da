"""The options of the command line are those declared in the configurations
(eascal.options): the same defaults, all in --help, each type refusing bad
text with one line and exit 2."""

import argparse
import dataclasses

import pytest

from eascal.calib.config import CalibrationConfig
from eascal.calib.windows import WindowConfig
from eascal.cli import build_parser, main
from eascal.cli import types as cli_types
from eascal.cli.arguments import field_defaults, show_option_default
from eascal.options import declared_options
from eascal.reco.selection import EventSelection
from eascal.sim.corsika_showers import CorsikaShowers
from eascal.sim.scenarios import DEMO_JITTER_NS
from eascal.sim.simulation import ShowerRealism, SimulationConfig

#: Each subcommand and the configurations whose options it offers.
COMMAND_CONFIGS = {
    "calibrate": (CalibrationConfig, EventSelection, WindowConfig),
    "reconstruct": (EventSelection,),
    "simulate": (SimulationConfig, ShowerRealism, CorsikaShowers),
}
CALIBRATE = ["calibrate", "HITS", "--geometry", "G", "--output", "O"]


def test_calibrate_defaults_are_the_dataclass_defaults():
    from eascal.cli.calibrate import calibration_config

    args = build_parser().parse_args(CALIBRATE)
    assert calibration_config(args) == CalibrationConfig()
    assert args.jump_sigma == WindowConfig().jump_sigma


def test_reconstruct_and_simulate_defaults_are_the_dataclass_defaults():
    from eascal.cli.selection import selection_from_args
    from eascal.cli.simulate import simulation_config

    args = build_parser().parse_args(["reconstruct", "H", "--geometry", "G", "--output", "E"])
    assert selection_from_args(args) == EventSelection()
    assert args.weights == CalibrationConfig().weights
    args = build_parser().parse_args(["simulate", "--output", "D"])
    # The one default of the command that is not the API's, declared as such.
    assert simulation_config(args) == SimulationConfig(jitter_ns=DEMO_JITTER_NS)
    args = build_parser().parse_args(["simulate", "--output", "D", "--realistic"])
    assert simulation_config(args).realism == ShowerRealism()


def _help(command, monkeypatch) -> str:
    """The help of ``command`` on one line (no wrapping to split a word)."""
    monkeypatch.setenv("COLUMNS", "100000")
    parser = build_parser(command)
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return " ".join(sub.choices[command].format_help().split())


@pytest.mark.parametrize("command", list(COMMAND_CONFIGS))
def test_every_declared_option_is_in_the_help_with_its_default(command, monkeypatch):
    text = _help(command, monkeypatch)
    for config in COMMAND_CONFIGS[command]:
        defaults = field_defaults(config)
        for name, opt in declared_options(config).items():
            if command == "reconstruct" and opt.flag not in text:
                continue  # reconstruct offers the selection only
            assert opt.flag in text, (command, name)
            if isinstance(defaults[name], bool):
                continue  # a flag: given or not
            value = DEMO_JITTER_NS if (command, name) == ("simulate", "jitter_ns") \
                else defaults[name]
            if opt.fills and value is not None:
                value = (value, *(defaults[f] for f in opt.fills))
            shown = show_option_default(opt, value)
            help_text = opt.help.format_map(defaults)
            # A command may add a note after the default ("; ~860 MB").
            assert f"{help_text} (default: {shown}" in text, (command, name)


def test_every_field_of_a_configuration_with_a_flag_declares_it():
    # The options declared are exactly the calibrate options of its configs.
    declared = {o.flag for c in COMMAND_CONFIGS["calibrate"] for o in declared_options(c).values()}
    parser = build_parser("calibrate")
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    flags = {s for a in sub.choices["calibrate"]._actions for s in a.option_strings}
    assert declared <= flags
    # Only fields the command line sets are declared; WindowConfig's length
    # and split points come from --window and --split-at through their parsers.
    assert set(declared_options(WindowConfig)) == {"jump_sigma"}
    assert {f.name for f in dataclasses.fields(WindowConfig)} == {
        "length_ns", "split_at_ns", "jump_sigma"}


def _declared_types():
    """(flag, type name, command) of every option whose declared type is a
    value type of eascal.cli.types."""
    seen = {}
    for command, configs in COMMAND_CONFIGS.items():
        for config in configs:
            for opt in declared_options(config).values():
                if isinstance(opt.type, str):
                    seen.setdefault(opt.type, (opt.flag, command))
    return seen


#: Text that each value type refuses.
BAD_TEXT = {"positive_int": "0", "positive_float": "-1", "non_negative_float": "-0.5",
            "at_least_one": "0.9",
            "harmonic": "1:0.05", "premodulation": "0.1", "zenith_range": "60",
            "front_thickness": "1:x", "health_sigma": "0", "field_branch": "energy=e",
            "time_ns": "yesterday"}


def test_every_value_type_has_bad_text_here():
    assert set(BAD_TEXT) == set(cli_types.__all__)
    assert set(_declared_types()) <= set(BAD_TEXT)


@pytest.mark.parametrize("type_name", sorted(BAD_TEXT))
def test_each_type_refuses_bad_text_with_exit_2(type_name, capsys):
    with pytest.raises(argparse.ArgumentTypeError):
        getattr(cli_types, type_name)(BAD_TEXT[type_name])
    flag, command = _declared_types().get(type_name, ("--branch", "calibrate"))
    base = {"calibrate": CALIBRATE, "reconstruct": ["reconstruct", "H", "--geometry", "G",
                                                    "--output", "E"],
            "simulate": ["simulate", "--output", "D"]}[command]
    extra = ["--realistic"] if command == "simulate" else []
    assert main(base + extra + [flag, BAD_TEXT[type_name]]) == 2
    err = capsys.readouterr().err.strip()
    named = BAD_TEXT[type_name].split("=")[0]  # --branch names the field
    assert len(err.splitlines()) == 1 and flag in err and f"'{named}'" in err, err


def test_flags_and_fields_say_the_same():
    # The flag is the field's name without its unit suffix; the exceptions
    # are options that fill several fields, n_events (--events) and the
    # simulator's noise_window_ns (--readout-window).
    units = ("_ns_per_m2", "_ns_per_m", "_ns", "_m", "_deg", "_hz")
    for config in (CalibrationConfig, EventSelection, WindowConfig, SimulationConfig,
                   ShowerRealism):
        for name, opt in declared_options(config).items():
            if opt.fills or name == "n_events":
                continue
            if config is ShowerRealism and name == "noise_window_ns":
                # The simulator's readout window: --noise-window is the
                # fits' noise window (EventSelection.noise_window_ns).
                assert opt.flag == "--readout-window"
                continue
            if config is SimulationConfig and name in ("event_rate_hz", "start_time_ns"):
                # simulate's --rate and --start (issue 14): a run has one rate
                # and one start, so the short flags are unambiguous.
                assert opt.flag == {"event_rate_hz": "--rate", "start_time_ns": "--start"}[name]
                continue
            stem = next((name[: -len(u)] for u in units if name.endswith(u)), name)
            stem = stem[:-1] if opt.repeat else stem
            assert opt.dest == stem, (config.__name__, name, opt.flag)
