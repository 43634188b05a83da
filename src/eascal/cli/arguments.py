"""argparse options built from the declarations of the configurations.

:func:`add_options` adds, for fields of a configuration dataclass that
declare an :func:`eascal.options.option`, the argparse options with the
declared flag, value type and help, and "(default: X)" from the field's
default; :func:`config_from_args` builds the configuration from the parsed
options (:func:`option_values` gives just the values). Every subcommand
declares its configuration options this way, so that each default is written
once, in the dataclass.
"""

from __future__ import annotations

import argparse
import dataclasses

from eascal.options import Option, declared_options

__all__ = ["add_options", "option_values", "config_from_args", "field_defaults", "show_default",
           "add_quiet_option", "progress_mode", "REQUIRED", "NOT_WRITTEN", "show_option_default"]

#: How the help of a required option ends.
REQUIRED = "(required)"
#: How the help of an output that is written only when asked for ends.
NOT_WRITTEN = "(default: not written)"


def field_defaults(config_class) -> dict:
    """Field name → default of every field of ``config_class`` that has one.

    >>> from eascal.calib.config import CalibrationConfig
    >>> field_defaults(CalibrationConfig)["max_passes"]
    50
    """
    return {f.name: f.default for f in dataclasses.fields(config_class)
            if f.default is not dataclasses.MISSING}


def show_default(value) -> str:
    """How a default reads in the help: floats with ``g``, integers (and
    whole floats from 1,000) with thousands separators
    (:func:`eascal.textformat.count`), a tuple as ``A:B``.

    >>> show_default(1e-3), show_default(1_000_000), show_default(1e4), show_default((0.0, 90.0))
    ('0.001', '1,000,000', '10,000', '0:90')
    """
    from eascal.textformat import count

    if isinstance(value, tuple):
        return ":".join(show_default(v) for v in value)
    if isinstance(value, float):
        if value.is_integer() and 1e3 <= abs(value) < 1e15:
            return count(value)
        return f"{value:g}"
    if isinstance(value, int) and not isinstance(value, bool):
        return count(value)
    return str(value)


def show_option_default(opt: Option, value) -> str:
    """How the default ``value`` of ``opt`` reads in the help: its
    ``default_text``, else :func:`show_default`, a time (type ``time_ns``)
    as ISO 8601 UTC as the user writes it, not as raw ns.

    >>> show_option_default(Option("--start", "start", type="time_ns"), 1767225600000000000)
    '2026-01-01T00:00:00Z'
    """
    if opt.default_text is not None:
        return opt.default_text
    if opt.type == "time_ns":
        from eascal.calib.windows import format_time_ns

        return format_time_ns(value)
    return show_default(value)


def _value_type(opt: Option):
    """The callable of the declared type (a builtin or a name in cli.types)."""
    if opt.type is None or callable(opt.type):
        return opt.type
    from eascal.cli import types

    if opt.type not in types.__all__:
        raise LookupError(f"{opt.flag}: no value type '{opt.type}' in eascal.cli.types")
    return getattr(types, opt.type)


def _command_default(name: str, opt: Option, defaults: dict):
    """The option's default: the field's, or the tuple of the fields it fills."""
    own = defaults[name]
    if opt.fills and own is not None:
        return (own, *(defaults[f] for f in opt.fills))
    return own


def _help(opt: Option, default, defaults: dict, note: str | None = None) -> str:
    text = opt.help.format_map(defaults)
    if isinstance(default, bool):
        return text.replace("%", "%%")  # a flag: given or not
    if opt.default_text is None and (
            default is None or (isinstance(default, tuple) and not opt.fills)):
        raise ValueError(f"{opt.flag}: a default of {default!r} needs a default_text")
    shown = show_option_default(opt, default)
    if note:
        shown = f"{shown}; {note}"
    # argparse %-formats the help: a literal % must be doubled.
    return f"{text} (default: {shown})".replace("%", "%%")


def add_options(parser, config_class, fields=None, *, defaults=None, notes=None,
                given_only: bool = False) -> None:
    """Add the declared options of ``config_class`` to ``parser``.

    Parameters
    ----------
    parser : argparse.ArgumentParser or argument group
    config_class : dataclass type
        Its fields that declare an :func:`eascal.options.option`.
    fields : sequence of str, optional
        The fields whose options to add, in this order (default: all that
        declare one, in their order).
    defaults : dict, optional
        Field name → this command's default where it is not the field's
        (shown in the help as such).
    notes : dict, optional
        Field name → what this command adds to the default in the help, e.g.
        how large the output it makes is: "(default: X; note)".
    given_only : bool, optional
        Store only the options given (argparse ``SUPPRESS``): the parsed
        namespace then lacks the others, and :func:`option_values` leaves
        their fields at the dataclass defaults. The help still shows them.

    Examples
    --------
    >>> from eascal.calib.config import CalibrationConfig
    >>> p = argparse.ArgumentParser(prog="eascal")
    >>> add_options(p, CalibrationConfig, ["tolerance_ns", "max_passes"])
    >>> p.parse_args(["--tolerance", "1e-4"])
    Namespace(tolerance=0.0001, max_passes=50)
    >>> "stop when no offset changes by more than this, ns (default: 0.001)" in " ".join(
    ...     p.format_help().split())
    True
    """
    declared = declared_options(config_class)
    values = {**field_defaults(config_class), **(defaults or {})}
    for name in declared if fields is None else fields:
        opt = declared[name]
        default = _command_default(name, opt, values)
        kwargs = {"dest": opt.dest, "help": _help(opt, default, values, (notes or {}).get(name))}
        if isinstance(default, bool):
            if default:
                raise ValueError(f"{opt.flag}: a flag sets True; its field must default to False")
            kwargs["action"] = "store_true"
        else:
            kwargs.update(type=_value_type(opt), metavar=opt.metavar, choices=opt.choices)
            if opt.repeat:
                kwargs["action"] = "append"
                default = list(default)
        kwargs["default"] = argparse.SUPPRESS if given_only else default
        parser.add_argument(opt.flag, **kwargs)


def option_values(config_class, args: argparse.Namespace) -> dict:
    """Field name → value of the declared options of ``config_class`` that
    ``args`` holds (a tuple value spread over the fields it fills).

    >>> from eascal.reco.selection import EventSelection
    >>> option_values(EventSelection, argparse.Namespace(zenith_range=(0.0, 60.0)))
    {'zenith_min_deg': 0.0, 'zenith_max_deg': 60.0}
    """
    values = {}
    for name, opt in declared_options(config_class).items():
        if not hasattr(args, opt.dest):
            continue
        value = getattr(args, opt.dest)
        if opt.fills and isinstance(value, tuple):
            values.update(zip((name, *opt.fills), value))
        else:
            values[name] = tuple(value) if opt.repeat else value
    return values


def config_from_args(config_class, args: argparse.Namespace, **fixed):
    """``config_class`` from the parsed options, plus the fields ``fixed``.

    Raises
    ------
    InputError
        From the configuration's checks, for values the types let through.

    Examples
    --------
    >>> from eascal.reco.selection import EventSelection
    >>> p = argparse.ArgumentParser()
    >>> add_options(p, EventSelection, ["min_event_hits", "front_thickness_ns"])
    >>> sel = config_from_args(EventSelection, p.parse_args(["--front-thickness", "2:25"]),
    ...                        front_slope_ns_per_m=0.05)
    >>> sel.front_thickness_ns, sel.front_thickness_radius_m, sel.front_thickness_index
    (2.0, 25.0, 1.0)
    """
    return config_class(**option_values(config_class, args), **fixed)


def add_quiet_option(parser) -> None:
    """``--quiet`` of a long command: no progress on stderr (errors and
    warnings still print; the result lines on stdout are unchanged).

    >>> p = argparse.ArgumentParser()
    >>> add_quiet_option(p)
    >>> progress_mode(p.parse_args([])), progress_mode(p.parse_args(["--quiet"]))
    (None, False)
    """
    parser.add_argument("-q", "--quiet", action="store_true",
                        help="no progress on stderr (by default a bar with an ETA on a "
                        "terminal, one line per pass and every few seconds of reading "
                        "elsewhere); errors and warnings still print")


def progress_mode(args):
    """The ``progress`` of :func:`eascal.progress.progress_bar` that the
    options ask for: False with ``--quiet``; else ``"auto"`` (a bar on a
    terminal, lines elsewhere) when the command runs as its own process
    (``args.progress_lines``, set by :func:`eascal.cli.main` from its
    caller, :mod:`eascal.cli.entry`), None (a bar on a terminal only) when
    :func:`eascal.cli.main` is called from Python, whose stderr is the
    caller's.

    >>> progress_mode(argparse.Namespace(progress_lines=True))
    'auto'
    >>> progress_mode(argparse.Namespace(progress_lines=True, quiet=True))
    False
    """
    from eascal.progress import AUTO

    if getattr(args, "quiet", False):
        return False
    return AUTO if getattr(args, "progress_lines", False) else None
