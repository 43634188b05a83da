"""The options of the robust fit and the event cuts
(:class:`eascal.reco.selection.EventSelection`), shared by ``reconstruct``
and ``calibrate``."""

from __future__ import annotations

from eascal.errors import InputError

__all__ = ["add_selection_options", "selection_from_args", "add_profile_output"]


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
    from eascal.cli.preflight import check_option_parents
    from eascal.reco.selection import EventSelection

    # First: an option without its parent is named as the user wrote it,
    # before the configuration refuses the field.
    check_option_parents(args)
    profile = getattr(args, "front_profile", None)
    if profile is not None and (args.front_slope or args.fit_front_slope
                                or args.front_thickness):
        raise InputError("--front-profile is not combined with --front-slope, "
                         "--fit-front-slope or --front-thickness")
    if getattr(args, "front_profile_output", None) is not None and profile is None:
        raise InputError("--front-profile-output needs --front-profile learn or P.csv")
    if not args.front_slope:
        for flag, given in (("--core ldf", args.core == "ldf" and profile is None),
                            ("--fit-front-slope", args.fit_front_slope),
                            ("--front-thickness", args.front_thickness)):
            if given:
                raise InputError(f"{flag} needs a conical front: give --front-slope NS/M > 0")
    return config_from_args(EventSelection, args)


def add_profile_output(parser) -> None:
    """Add ``--front-profile-output``, the CSV of the front profile.

    >>> import argparse
    >>> p = argparse.ArgumentParser()
    >>> add_profile_output(p)
    >>> p.parse_args(["--front-profile-output", "p.csv"]).front_profile_output.name
    'p.csv'
    """
    from pathlib import Path

    from eascal.cli.arguments import NOT_WRITTEN

    parser.add_argument("--front-profile-output", type=Path, metavar="P.csv",
                        help="also write the front profile of --front-profile (learned, with "
                        f"its errors) as a CSV that --front-profile P.csv applies {NOT_WRITTEN}")
