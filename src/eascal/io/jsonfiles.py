"""The machine-readable summaries: strict JSON, no NaN, written atomically.

:func:`write_json` writes one; :func:`json_ready` is the conversion it makes
(numpy values to Python ones, NaN and ±inf to None), for a caller that
serialises by itself (:mod:`eascal.report`).
"""

from __future__ import annotations

import json
import math
import os

import numpy as np

from eascal.io.atomic import atomic_output

__all__ = ["json_ready", "write_json"]


def json_ready(obj):
    """``obj`` with numpy scalars and arrays turned into Python numbers and
    lists, tuples into lists, paths into strings, and NaN and ±inf into None.

    A ``default=`` hook alone cannot do this: ``json`` calls it only for
    objects it cannot encode, and a float NaN (``np.float64`` included, a
    subclass of float) is encoded, as the invalid token ``NaN``, without it.

    Examples
    --------
    >>> json_ready({"offsets": np.array([1.5, np.nan]), np.int64(3): (np.float32(0.5),)})
    {'offsets': [1.5, None], 3: [0.5]}
    """
    if isinstance(obj, dict):
        return {(k.item() if isinstance(k, np.generic) else k): json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_ready(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_ready(obj.tolist())
    if isinstance(obj, np.generic):
        return json_ready(obj.item())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    return obj


def write_json(path, obj) -> None:
    """Write ``obj`` as strict JSON (indent 2), atomically.

    Numpy scalars and arrays become numbers and lists; NaN and ±inf, which
    JSON cannot hold, become ``null``.

    Parameters
    ----------
    path : str or os.PathLike
        Written atomically (:func:`~eascal.io.atomic_output`).
    obj : dict, list or scalar
        Made of dicts, lists, tuples, strings, numbers, booleans, None,
        numpy scalars and arrays, and paths.

    Raises
    ------
    TypeError
        For an object JSON cannot represent; nothing is written.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> with tempfile.TemporaryDirectory() as d:
    ...     write_json(Path(d) / "summary.json", {"chi2": np.float64(np.inf), "n": np.int32(4)})
    ...     print((Path(d) / "summary.json").read_text(), end="")
    {
      "chi2": null,
      "n": 4
    }
    """
    text = json.dumps(json_ready(obj), indent=2, allow_nan=False)
    with atomic_output(path) as temp:
        temp.write_text(text + "\n", encoding="utf-8")
