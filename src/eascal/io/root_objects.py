"""ROOT object trees: the branches of split event classes, as C++ frameworks
write them (an ``Event`` whose hits are a ``TClonesArray`` or a
``std::vector<Hit>`` of hit objects).

ROOT splits such a class into one branch per member, nested under the
object's branch: ``Event/ev_n`` (one value per entry) beside
``Event/HitsE/HitsE.time`` (one value per hit of the collection, a jagged
array per entry). eascal reads these members as the branches of a jagged
tree (:class:`eascal.io.RootLayout`, ``kind="jagged"``); this module finds a
branch by its path (uproot's syntax: ``/`` between nested branches, the
member's own name alone also found) and says in one line why a branch that is
not plain numbers cannot be read: a split object or collection given instead
of one of its members, an object stored whole (unsplit), a collection inside
a collection.

:data:`ENTRY` (``@entry``) names the entry number as the event id, for trees
whose events carry no id of their own.
"""

from __future__ import annotations

import difflib

from eascal.errors import InputError

__all__ = ["ENTRY", "find_branch", "unsupported_branch"]

#: The ``event_id`` "branch" that is the entry number of the tree (a name no
#: ROOT branch has: ``@`` is not a C++ identifier character).
ENTRY = "@entry"
#: What to do about an object stored whole.
_WRITE_SPLIT = "write the tree split (ROOT's default, split level 99)"


def find_branch(tree, name: str, *, path, tree_name: str):
    """The branch ``name`` of ``tree``: a full path (``Event/HitsE/HitsE.time``)
    or any name uproot resolves (``HitsE.time``).

    Raises
    ------
    InputError
        Naming the branch: when a branch of the path holds whole objects
        (unsplit, so that its members have no branches), or when there is no
        such branch (with the tree's branches and the closest one).

    Examples
    --------
    >>> import pytest; uproot = pytest.importorskip("uproot")  # the [root] extra
    >>> import tempfile, numpy as np
    >>> from pathlib import Path
    >>> with tempfile.TemporaryDirectory() as d:
    ...     with uproot.recreate(Path(d) / "t.root") as f:
    ...         f["T"] = {"time": np.zeros(2)}
    ...     with uproot.open(Path(d) / "t.root") as f:
    ...         found = find_branch(f["T"], "time", path="t.root", tree_name="T").name
    ...         try:
    ...             find_branch(f["T"], "tme", path="t.root", tree_name="T")
    ...         except InputError as err:
    ...             message = str(err)
    >>> found
    'time'
    >>> message
    "t.root, column 'tme': missing branch in tree 'T' (its branches: time; the closest: 'time')"
    """
    try:
        return tree[name]
    except KeyError:
        pass
    present = tree.keys()
    # A branch of the path that holds whole objects: their members have no branch.
    for key in present:
        if name.startswith((key + "/", key + ".")):
            parent = tree[key]
            why = None if parent.branches else unsupported_branch(parent, per_hit_array=True)
            if why is not None and not parent.typename.endswith("[]"):
                why = (f"holds whole {parent.typename} objects (stored unsplit), whose members "
                       f"have no branches of their own; {_WRITE_SPLIT}")
            if why is not None:
                raise InputError(f"is not a branch: '{key}' {why}", file=path, column=name)
    close = difflib.get_close_matches(name, present, n=1)
    hint = f"; the closest: '{close[0]}'" if close else ""
    raise InputError(f"missing branch in tree '{tree_name}' (its branches: "
                     f"{', '.join(present) or 'none'}{hint})", file=path, column=name)


def _holds_objects(branch) -> bool:
    import uproot

    return isinstance(branch.interpretation, uproot.interpretation.objects.AsObjects)


#: Members of TObject that every split TObject-derived class carries: never
#: the example of a member to read.
_TOBJECT_MEMBERS = ("TObject", "fUniqueID", "fBits")


def _member_example(branch, name: str) -> str:
    """The path of a first member of plain numbers under ``branch``, given as
    ``name``."""
    for sub in branch.branches:
        if sub.name.rpartition(".")[2] in _TOBJECT_MEMBERS:
            continue
        if not sub.branches:
            return f"{name}/{sub.name}"
        return _member_example(sub, f"{name}/{sub.name}")
    return f"{name}/{branch.branches[0].name}"


def unsupported_branch(branch, *, per_hit_array: bool, name: str | None = None) -> str | None:
    """Why ``branch`` holds no plain numbers, when it is part of an object
    tree (None for any other branch): the message's text. ``name``: the
    branch as the user gave it (default its own name).

    Examples
    --------
    >>> class Leaf:
    ...     def __init__(self, name):
    ...         self.name, self.branches = name, []
    >>> class Branch:  # a split collection, as uproot shows one
    ...     typename, name, interpretation = "TClonesArray*", "HitsE", None
    ...     branches = [Leaf("HitsE.fUniqueID"), Leaf("HitsE.id"), Leaf("HitsE.time")]
    >>> unsupported_branch(Branch(), per_hit_array=True, name="Event/HitsE")
    "is a split TClonesArray* (members HitsE.fUniqueID, HitsE.id, HitsE.time): give the branch of one member, e.g. 'Event/HitsE/HitsE.id'"
    """
    if branch.branches:
        members = [b.name for b in branch.branches]
        shown = ", ".join(members[:8]) + (", …" if len(members) > 8 else "")
        example = _member_example(branch, branch.name if name is None else name)
        return (f"is a split {branch.typename} (members {shown}): give the branch of one "
                f"member, e.g. '{example}'")
    if not _holds_objects(branch):
        return None
    if branch.typename.endswith("[]"):
        # A collection member of a split collection: one collection per hit.
        return (f"is a collection inside a collection ({branch.typename}): eascal reads one "
                "array of hits per entry; store the hits in one collection of the event")
    what = ("an array of one value per hit" if per_hit_array else "one value per entry")
    return (f"holds whole {branch.typename} objects (stored unsplit), expected plain numbers "
            f"({what}); {_WRITE_SPLIT}")
