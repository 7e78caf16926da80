"""metrics.json and timeseries.csv: the machine-readable results of a run (contract in
docs/architecture.md)."""

from __future__ import annotations

import io
import json
import math
from collections.abc import Mapping, Sequence

import numpy as np

from cosim.assess.figures import FIGURES
from cosim.process.files import atomic_write_bytes


_PANTOGRAPH_KEYS = ("name",) + FIGURES


_ACCEPTANCE_KEYS = ("standard", "speed_kmh", "passed", "rows")


_ROW_KEYS = ("figure", "value", "low", "high", "passed")


# extensions (cosim.assess.criteria.evaluate_criteria)
_ACCEPTANCE_EXTRA = ("kind", "verdict", "parameters", "file")


_ROW_EXTRA = ("criterion", "label", "pantograph", "applicable", "strict_low", "strict_high",
              "source", "confirmed", "placeholder", "expected_deviation", "deviation_reason")


def _plain(obj, where: str):
    """Convert numpy scalars/arrays to JSON builtins; reject non-finite floats."""
    if isinstance(obj, Mapping):
        return {str(k): _plain(v, f"{where}.{k}") for k, v in obj.items()}
    if isinstance(obj, (list, tuple, np.ndarray)):
        return [_plain(v, f"{where}[{i}]") for i, v in enumerate(obj)]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        if not math.isfinite(v):
            raise ValueError(f"metrics value {where} is not finite: {v!r}")
        return v
    if obj is None or isinstance(obj, str):
        return obj
    raise ValueError(f"metrics value {where} has unsupported type {type(obj).__name__}")


def _exact_keys(d, keys: Sequence[str], where: str, optional: Sequence[str] = ()) -> dict:
    if not isinstance(d, Mapping):
        raise ValueError(f"{where} must be a mapping, got {type(d).__name__}")
    missing = [k for k in keys if k not in d]
    extra = [k for k in d if k not in keys and k not in optional]
    if missing:
        raise ValueError(f"{where} lacks {', '.join(missing)}")
    if extra:
        raise ValueError(f"{where} has unknown keys {', '.join(map(str, extra))}")
    return {k: d[k] for k in (*keys, *optional) if k in d}


def write_metrics_json(path, pantographs, acceptance, run, windows=None) -> None:
    """Write ``metrics.json`` per docs/architecture.md §2.

    ``pantographs``: sequence of mappings with exactly ``name`` and the eight figures
    (:data:`cosim.assess.figures.FIGURES`). ``acceptance``: ``None`` (key omitted) or the mapping
    ``{"standard", "speed_kmh", "passed", "rows": [{"figure", "value", "low", "high",
    "passed"}]}`` (:func:`cosim.assess.standards.evaluate_acceptance`), extended by ``kind``,
    ``verdict``, ``parameters``, ``file`` and per row ``criterion``, ``label``, ``pantograph``,
    ``applicable``, ``strict_low``, ``strict_high``, ``source``, ``confirmed``, ``placeholder``,
    ``expected_deviation``, ``deviation_reason`` (:func:`cosim.assess.criteria.evaluate_criteria`;
    low/high null where unbounded). ``run``: mapping written as given
    (``wall_s``, ``simulated_s``, ``real_time_factor``, ``macro_step_s``, ``macro_steps``,
    ``modes_contact_wire``, ``modes_messenger``, ``master``). numpy scalars are converted;
    missing/unknown keys or non-finite numbers raise ValueError before anything is written.
    ``windows`` (extension, lines of tension sections): None (key omitted) or a list of
    ``{"name", "start_m", "end_m", "pantographs": [{"name", <figures>}]}``; a figure that
    cannot be computed from the run (uplift without per-arm records) is ``null``.
    """
    if isinstance(pantographs, Mapping) or not isinstance(pantographs, Sequence):
        raise ValueError("pantographs must be a sequence of mappings")
    if not pantographs:
        raise ValueError("pantographs is empty")
    pants = []
    for i, p in enumerate(pantographs):
        entry = _exact_keys(p, _PANTOGRAPH_KEYS, f"pantographs[{i}]")
        if not isinstance(entry["name"], str):
            raise ValueError(f"pantographs[{i}].name must be a string")
        pants.append(_plain(entry, f"pantographs[{i}]"))
    doc = {"pantographs": pants}
    if acceptance is not None:
        acc = _exact_keys(acceptance, _ACCEPTANCE_KEYS, "acceptance", _ACCEPTANCE_EXTRA)
        acc["rows"] = [_exact_keys(r, _ROW_KEYS, f"acceptance.rows[{i}]", _ROW_EXTRA)
                       for i, r in enumerate(acc["rows"])]
        speed = float(acc["speed_kmh"])
        acc["speed_kmh"] = int(speed) if speed.is_integer() else speed
        doc["acceptance"] = _plain(acc, "acceptance")
    if not isinstance(run, Mapping):
        raise ValueError("run must be a mapping")
    doc["run"] = _plain(dict(run), "run")
    if windows is not None:
        doc["windows"] = _plain(list(windows), "windows")
    text = json.dumps(doc, indent=2, allow_nan=False) + "\n"
    atomic_write_bytes(path, text.encode("utf-8"))


def write_timeseries_csv(path, columns: Mapping[str, np.ndarray]) -> None:
    """Write a CSV with the header ``name1,name2,...`` (names as given, carrying their units,
    e.g. ``t_s,x_1_m,F_1_N``) and one row per sample (``%.12g``). Columns must be 1-D and of
    equal length; names must not contain commas, quotes or line breaks. Atomic."""
    if not isinstance(columns, Mapping) or not columns:
        raise ValueError("columns must be a non-empty mapping name -> 1-D array")
    names, arrays = [], []
    n = None
    for name, a in columns.items():
        if not isinstance(name, str) or not name or any(c in name for c in ',"\r\n'):
            raise ValueError(f"column name {name!r} must be a non-empty string without , \" or newline")
        arr = np.asarray(a, dtype=float)
        if arr.ndim != 1:
            raise ValueError(f"column {name!r} must be 1-D, got shape {arr.shape}")
        if n is None:
            n = arr.size
        elif arr.size != n:
            raise ValueError(f"column {name!r} has {arr.size} samples, expected {n}")
        names.append(name)
        arrays.append(arr)
    buf = io.StringIO()
    buf.write(",".join(names) + "\n")
    if n:
        np.savetxt(buf, np.column_stack(arrays), fmt="%.12g", delimiter=",")
    atomic_write_bytes(path, buf.getvalue().encode("utf-8"))

