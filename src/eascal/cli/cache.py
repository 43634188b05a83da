"""``eascal cache``: list or clear the columnar cache of ``calibrate
--out-of-core`` (:mod:`eascal.io.hits_cache`)."""

from __future__ import annotations

__all__ = ["HELP", "add_parser", "run"]

HELP = "list or clear the columnar hits cache of 'calibrate --out-of-core'"


def add_parser(subparsers):
    """Add ``cache`` to the subcommands; its parser.

    >>> import argparse
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> p.parse_args(["clear", "--cache-dir", "/tmp/c"]).action
    'clear'
    """
    from eascal.cli.arguments import add_options
    from eascal.io.hits_cache import HitsCacheOptions

    p = subparsers.add_parser("cache", help=HELP,
                              description="List or clear the entries of the columnar hits "
                              "cache that 'eascal calibrate --out-of-core' writes on its first "
                              "pass (docs: README, 'Out of core').")
    p.add_argument("action", choices=("list", "clear"),
                   help="list: each entry, its input and size; clear: remove every entry "
                   "(whole or left by a pass cut short) and say what was removed")
    add_options(p, HitsCacheOptions, ("cache_dir",))
    p.set_defaults(run=run)
    return p


def run(args) -> int:
    """Run ``eascal cache`` with the parsed ``args``: print what it did; the exit code.

    Examples
    --------
    >>> import argparse, tempfile
    >>> p = add_parser(argparse.ArgumentParser().add_subparsers())
    >>> with tempfile.TemporaryDirectory() as d:
    ...     code = run(p.parse_args(["clear", "--cache-dir", d]))
    removed 0 files (0 bytes) from ...
    """
    from eascal.cli.exit_codes import EXIT_OK
    from eascal.io import hits_cache
    from eascal.textformat import count

    directory = hits_cache.HitsCacheOptions(cache_dir=args.cache_dir).directory()
    if args.action == "clear":
        n_files, n_bytes = hits_cache.clear_cache(directory)
        print(f"removed {count(n_files)} files ({count(n_bytes)} bytes) from {directory}")
        return EXIT_OK
    entries = hits_cache.list_cache(directory)
    for e in entries:
        print(f"{e['name']}  {count(e['bytes'])} bytes  {_described(e)}")
    total = sum(e["bytes"] for e in entries)
    print(f"{len(entries)} entries, {count(total)} bytes in {directory}")
    return EXIT_OK


def _described(entry: dict) -> str:
    """What an entry of :func:`eascal.io.hits_cache.list_cache` holds, in words.

    >>> _described({"partial": True, "orphaned": True, "n_hits": None})
    'partial, left by a pass that was killed (the next entry written removes it)'
    """
    from eascal.textformat import count

    if entry["orphaned"]:
        return "partial, left by a pass that was killed (the next entry written removes it)"
    if entry["partial"]:
        return "partial (a pass running, or one on another host)"
    if entry["n_hits"] is None:
        return "unreadable"
    return f"{count(entry['n_hits'])} hits of {entry['path']}"
