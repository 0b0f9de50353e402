"""The finished runs of a comparison, on disk, keyed by their settings.

A comparison (``kinetrack compare``) is many independent runs: one prior, recording,
scenario, particle count and seed each.  :class:`RunStore` keeps every finished run as
one small JSON file in ``OUT/runs/``, written atomically (:mod:`observations.atomic`) the
moment the run ends, under a name that is the hash of its settings.  So:

- an interrupted comparison (Ctrl-C, a killed process, a lost machine) loses at most
  the runs that were in flight; the same command again finds the finished ones and runs
  only the rest;
- a comparison extended with more seeds, particle counts, priors, scenarios or test
  recordings runs only the new cells;
- results from two commands whose *shared* settings differ (another ``--train``,
  ``--moves``, ``--frames``...) are never mixed: :meth:`RunStore.open` refuses the folder
  and names the settings that differ.

The shared settings, the *context*, are saved once in ``OUT/runs/context.json``; a run's
own settings (its *key*: prior, recording, scenario, particles, seed, inflation, and
what it was for) name its file.  A file that cannot be read is treated as not run (a
process killed while writing one leaves only a hidden temporary file, never a torn run:
the rename is atomic; :meth:`RunStore.open` removes such leftovers, so one folder takes
one comparison at a time).
"""
from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any, Mapping

from observations.atomic import atomic_write_text

__all__ = ["RunStore", "json_safe", "dumps_json"]

CONTEXT_FILE = "context.json"
FORMAT = 1


def json_safe(value: Any) -> Any:
    """``value`` with every non-finite float replaced by ``None``: JSON has no NaN or
    Infinity (``json.dumps`` writes them as tokens most readers refuse), and a
    non-finite figure means "no number", which ``null`` says."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if hasattr(value, "item") and getattr(value, "shape", None) == ():      # numpy scalars
        return json_safe(value.item())
    if hasattr(value, "tolist"):                                            # numpy arrays
        return json_safe(value.tolist())
    return value


def dumps_json(value: Any, indent: int | None = 2) -> str:
    """Strict JSON of ``value`` (:func:`json_safe` first; ``allow_nan=False``)."""
    return json.dumps(json_safe(value), indent=indent, allow_nan=False)


def _canonical(value: Mapping) -> str:
    return json.dumps(json_safe(value), sort_keys=True, separators=(",", ":"), allow_nan=False)


class RunStore:
    """One folder of finished runs that share a context (see the module docstring).

    Use :meth:`open`; ``folder`` is ``OUT/runs``.
    """

    def __init__(self, folder: Path, context: dict):
        self.folder = Path(folder)
        self.context = json_safe(dict(context))
        self._context_hash = hashlib.sha256(_canonical(self.context).encode()).hexdigest()[:16]

    @classmethod
    def open(cls, out_dir: str | Path, context: dict, what: str = "--out") -> "RunStore":
        """The store in ``out_dir/runs``, created if new.

        Raises ``ValueError`` (naming ``what`` and the folder) when ``out_dir`` is a file,
        when it holds results not made by a store (a ``results.json`` without ``runs/``),
        or when its runs were made with another context: the message names each setting
        that differs, with both values.
        """
        out_dir = Path(out_dir)
        if out_dir.exists() and not out_dir.is_dir():
            raise ValueError(f"{what} {out_dir}: exists and is not a folder")
        folder = out_dir / "runs"
        store = cls(folder, context)
        ctx_file = folder / CONTEXT_FILE
        for tmp in folder.glob(".*.tmp"):     # left by a process killed mid-write (never a run)
            tmp.unlink(missing_ok=True)
        if ctx_file.is_file():
            try:
                saved = json.loads(ctx_file.read_text(encoding="utf-8"))
                old = saved["context"]
            except (OSError, ValueError, KeyError, TypeError) as exc:
                raise ValueError(f"{what} {out_dir}: unreadable {ctx_file} ({exc}); choose another {what}") from None
            if old != store.context:
                diff = [f"{k}: {old.get(k, '(unset)')!r} there, {store.context.get(k, '(unset)')!r} here"
                        for k in sorted(set(old) | set(store.context)) if old.get(k) != store.context.get(k)]
                raise ValueError(f"{what} {out_dir}: holds runs made with other settings ({'; '.join(diff)}); "
                                 f"run with the same settings to resume or extend them, or choose another {what}")
        else:
            if (out_dir / "results.json").exists():
                raise ValueError(f"{what} {out_dir}: holds a results.json that no resumable comparison made; "
                                 f"choose another {what} (nothing there is overwritten)")
            folder.mkdir(parents=True, exist_ok=True)
            atomic_write_text(ctx_file, dumps_json({"format": FORMAT, "context": store.context}) + "\n")
        return store

    def _path(self, key: Mapping) -> Path:
        digest = hashlib.sha256((self._context_hash + _canonical(key)).encode()).hexdigest()[:24]
        return self.folder / f"{digest}.json"

    def get(self, key: Mapping) -> list[dict] | None:
        """The rows of the finished run ``key``, or ``None`` if it has not run (or its
        file is unreadable, or holds another key: a hash collision is not trusted)."""
        path = self._path(key)
        try:
            record = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        if not isinstance(record, dict) or record.get("key") != json_safe(dict(key)):
            return None
        rows = record.get("rows")
        return rows if isinstance(rows, list) else None

    def put(self, key: Mapping, rows: list[dict]) -> Path:
        """Save a finished run's ``rows`` under ``key``, atomically."""
        path = self._path(key)
        atomic_write_text(path, dumps_json({"key": dict(key), "rows": rows}, indent=None) + "\n")
        return path

    def __len__(self) -> int:
        return sum(1 for p in self.folder.glob("*.json") if p.name != CONTEXT_FILE)
