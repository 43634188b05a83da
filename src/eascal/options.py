"""Options declared once, in the metadata of the configuration's fields.

A configuration dataclass (:class:`~eascal.calib.config.CalibrationConfig`,
:class:`~eascal.reco.selection.EventSelection`,
:class:`~eascal.sim.simulation.SimulationConfig`,
:class:`~eascal.sim.simulation.ShowerRealism`,
:class:`~eascal.calib.windows.WindowConfig`) declares each field that the
command line sets with :func:`option`: the flag, the help text and the value
type. The default is the field's own. :mod:`eascal.cli.arguments` builds the
argparse options from these declarations (the help with "(default: X)") and
the configuration back from the parsed options, so that the API and the
command line cannot drift apart.

The flag is the field's name without its unit suffix (``tolerance_ns`` is
``--tolerance``, ``theta_max_deg`` ``--theta-max``), in the singular for an
option given once per value (``harmonics``: ``--harmonic``).

This module only declares: it imports neither argparse nor the CLI, so that
the configurations, which sit below the CLI, can use it. The value types are
named (``type="positive_float"``) and live in :mod:`eascal.cli.types`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

__all__ = ["Option", "option", "declared_options"]

#: Key of the :class:`Option` in a field's metadata.
METADATA_KEY = "eascal.option"


@dataclass(frozen=True)
class Option:
    """The command-line face of one configuration field.

    Attributes
    ----------
    flag : str
        The option, e.g. ``"--tolerance"``.
    help : str
        What it does, without its default (added from the field's). It may
        name the defaults of the configuration's fields as ``{name}`` or
        ``{name:g}``, filled in from the dataclass.
    type : type or str, optional
        ``int``, ``float``, or the name of a value type of
        :mod:`eascal.cli.types` that turns the text into the value. None
        takes the text as it is (with ``choices``), or, for a bool field, a
        flag without a value that sets True.
    metavar : str, optional
    choices : tuple, optional
    repeat : bool
        Given once per value (argparse ``append``); the field gets the tuple
        of the values.
    default_text : str, optional
        How the default reads in the help; needed where the default is None
        (it says what None means) and for a tuple default.
    fills : tuple of str
        Further fields filled by the value, a tuple: its first element is
        this field, the next ones these fields in order; a shorter tuple
        leaves the remaining fields at their defaults.
    """

    flag: str
    help: str
    type: object = None
    metavar: str | None = None
    choices: tuple | None = None
    repeat: bool = False
    default_text: str | None = None
    fills: tuple = ()

    @property
    def dest(self) -> str:
        """The attribute argparse stores the value in.

        >>> Option("--min-event-hits", "cut events with fewer hits").dest
        'min_event_hits'
        """
        return self.flag.lstrip("-").replace("-", "_")


def option(flag: str, help: str, *, type=None, metavar=None, choices=None, repeat=False,
           default_text=None, fills=()) -> dict:
    """The metadata of a configuration field that the command line sets.

    Parameters are those of :class:`Option`.

    Returns
    -------
    dict
        For ``dataclasses.field(metadata=...)``.

    Examples
    --------
    >>> from dataclasses import dataclass, field
    >>> @dataclass(frozen=True)
    ... class Fit:
    ...     tolerance_ns: float = field(default=1e-3, metadata=option(
    ...         "--tolerance", "stop when no offset changes by more than this (ns)",
    ...         type="positive_float", metavar="NS"))
    >>> declared_options(Fit)["tolerance_ns"].flag
    '--tolerance'
    """
    return {METADATA_KEY: Option(flag, help, type, metavar, None if choices is None
                                 else tuple(choices), repeat, default_text, tuple(fills))}


def declared_options(config_class) -> dict[str, Option]:
    """Field name → :class:`Option` of every field of ``config_class`` that
    declares one, in the order of the fields.

    >>> from eascal.reco.selection import EventSelection
    >>> declared_options(EventSelection)["min_event_hits"].flag
    '--min-event-hits'
    """
    return {f.name: f.metadata[METADATA_KEY] for f in dataclasses.fields(config_class)
            if METADATA_KEY in f.metadata}
