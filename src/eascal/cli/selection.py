"""The options of the robust fit and the event cuts
(:class:`eascal.reco.selection.EventSelection`), shared by ``reconstruct``
and ``calibrate``."""

from __future__ import annotations

from eascal.errors import InputError

__all__ = ["add_selection_options", "selection_from_args"]


def add_selection_options(parser) -> None:
    """Add the declared options of EventSelection, in a group of their own.

    >>> import argparse
    >>> p = argparse.ArgumentParser()
    >>> add_selection_options(p)
    >>> p.parse_args(["--min-event-hits", "5"]).min_event_hits
    5
    """
    from eascal.cli.arguments import add_options
    from eascal.reco.selection import EventSelection

    add_options(parser.add_argument_group("robust fit and event selection"), EventSelection)


def selection_from_args(args):
    """The EventSelection of the parsed options.

    Raises
    ------
    InputError
        For a front option given without the cone it needs, or values that
        EventSelection refuses.

    Examples
    --------
    >>> import argparse
    >>> p = argparse.ArgumentParser()
    >>> add_selection_options(p)
    >>> selection_from_args(p.parse_args(["--zenith-range", "0:60"])).zenith_max_deg
    60.0
    >>> selection_from_args(p.parse_args(["--core", "ldf"]))
    Traceback (most recent call last):
    eascal.errors.InputError: --core ldf needs a conical front: give --front-slope NS/M > 0
    """
    from eascal.cli.arguments import config_from_args
    from eascal.reco.selection import EventSelection

    if not args.front_slope:
        for flag, given in (("--core ldf", args.core == "ldf"),
                            ("--fit-front-slope", args.fit_front_slope),
                            ("--front-thickness", args.front_thickness)):
            if given:
                raise InputError(f"{flag} needs a conical front: give --front-slope NS/M > 0")
    return config_from_args(EventSelection, args)
