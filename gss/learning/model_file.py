"""The trained-model file: one `.npz` of arrays with a JSON header (docs/design.md#model-file).

The header (UTF-8 JSON stored as the uint8 array `__header__`) holds the format name and
version, free metadata (feature lists per function, variable names, basis counts, γ/horizon,
training info) and, per array, its dtype, shape and SHA-256, so a load proves the arrays are the
ones saved. Loading uses only numpy + json with `allow_pickle=False`: no training code, no pickle.
"""

from __future__ import annotations

import hashlib
import json
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

FORMAT = "gss-model"
VERSION = 1
HEADER_KEY = "__header__"


def _digest(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()


def save_model(path: str | Path, arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> None:
    """Write arrays (numeric/bool only) and JSON-serialisable `meta` into one .npz file."""
    out: dict[str, np.ndarray] = {}
    table: dict[str, dict[str, Any]] = {}
    for name, a in arrays.items():
        if name == HEADER_KEY:
            raise ValueError(f"array name {HEADER_KEY!r} is reserved")
        a = np.asarray(a)
        if a.dtype.kind not in "biufc":
            raise ValueError(f"array {name!r} has non-numeric dtype {a.dtype}")
        out[name] = a
        table[name] = {"dtype": a.dtype.str, "shape": list(a.shape), "sha256": _digest(a)}
    header = {"format": FORMAT, "version": VERSION, "meta": dict(meta), "arrays": table}
    out[HEADER_KEY] = np.frombuffer(json.dumps(header, sort_keys=True).encode(), dtype=np.uint8)
    with open(path, "wb") as fh:
        np.savez_compressed(fh, **out)


def load_model(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read a model file → (arrays, meta). Any damage or mismatch raises ValueError."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if HEADER_KEY not in z.files:
                raise ValueError(f"{path}: not a {FORMAT} file (no {HEADER_KEY})")
            header = json.loads(z[HEADER_KEY].tobytes().decode())
            arrays = {k: z[k] for k in z.files if k != HEADER_KEY}
    except FileNotFoundError:
        raise
    except ValueError as e:
        if str(e).startswith(str(path)):
            raise
        if "allow_pickle" in str(e):  # numpy's advice to unpickle: never right for a model
            raise ValueError(f"{path}: unreadable model file (not an npz archive)") from e
        raise ValueError(f"{path}: unreadable model file ({e})") from e
    except (zipfile.BadZipFile, EOFError, OSError, KeyError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: damaged or truncated model file ({e})") from e
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise ValueError(f"{path}: not a {FORMAT} file")
    if header.get("version") != VERSION:
        raise ValueError(f"{path}: format version {header.get('version')}, expected {VERSION}")
    table = header.get("arrays", {})
    if set(table) != set(arrays):
        raise ValueError(f"{path}: arrays {sorted(set(table) ^ set(arrays))} missing or extra")
    for name, spec in table.items():
        a = arrays[name]
        if a.dtype.str != spec["dtype"] or list(a.shape) != spec["shape"]:
            raise ValueError(f"{path}: array {name!r} has wrong dtype/shape")
        if _digest(a) != spec["sha256"]:
            raise ValueError(f"{path}: array {name!r} fails its checksum")
    return arrays, header["meta"]
