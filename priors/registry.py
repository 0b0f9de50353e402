"""Prior kinds: which class reads the records of each ``kind``.

A model file (:mod:`priors.persist`) names the kind of prior it holds in its metadata
record (``"gfmm"``, ``"local"``, ...).  Each prior class registers the kind it writes,

    @register("local")
    class LocalDiffusion(...):
        ...

and :func:`prior_class` finds the class of a kind.  This module is the bottom of
:mod:`priors`' persistence: it imports no prior module.  The built-in kinds are declared
in :data:`BUILTIN_KINDS` by the name of the module that defines them, and a lookup of
one imports that module (whose classes then register themselves), so that reading a
file imports only the prior it holds, and nothing has to be imported beforehand.
"""
from __future__ import annotations

import importlib
from typing import Callable, TypeVar

__all__ = ["BUILTIN_KINDS", "register", "prior_class", "kinds"]

#: Kind -> the module that defines and registers it, for every prior kinetrack ships.
#: Each of these modules registers exactly the kinds listed for it.
BUILTIN_KINDS: dict[str, str] = {
    "diffusion": "priors.diffusion",
    "local": "priors.diffusion",
    "gfmm": "priors.kinematic",
    "factored": "priors.factored",
    "momentum": "priors.momentum",
    "sklearn": "priors.tangent_gmm",
}

_CLASSES: dict[str, type] = {}

T = TypeVar("T", bound=type)


def _name(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


def register(kind: str) -> Callable[[T], T]:
    """Class decorator: ``cls`` reads and writes the records of ``kind``.

    Parameters
    ----------
    kind : str
        The ``kind`` its records carry in their metadata.  The decorator sets it as the
        class's ``record_kind``.

    Returns
    -------
    callable
        The decorator; it returns the class unchanged but for ``record_kind``.

    Raises
    ------
    ValueError
        ``kind`` is not a non-empty string, or it is registered to another class.
    TypeError
        The class has no ``to_record`` or ``from_record``.
    """
    if not isinstance(kind, str) or not kind:
        raise ValueError(f"a prior kind must be a non-empty string, got {kind!r}")

    def decorate(cls: T) -> T:
        for method in ("to_record", "from_record"):
            if not callable(getattr(cls, method, None)):
                raise TypeError(f"{_name(cls)}: a registered prior needs a {method} method")
        known = _CLASSES.get(kind)
        if known is not None and _name(known) != _name(cls):    # the same class again: a module reload
            raise ValueError(f"prior kind '{kind}' is already registered to {_name(known)}, "
                             f"cannot register {_name(cls)}")
        cls.record_kind = kind
        _CLASSES[kind] = cls
        return cls

    return decorate


def kinds() -> tuple[str, ...]:
    """Every kind that can be read: the registered ones and the built-in ones, sorted."""
    return tuple(sorted(set(_CLASSES) | set(BUILTIN_KINDS)))


def prior_class(kind: str) -> type:
    """The class that reads the records of ``kind``.

    A built-in kind not registered yet is registered first, by importing its module
    (:data:`BUILTIN_KINDS`).

    Parameters
    ----------
    kind : str
        A record's ``kind``.

    Returns
    -------
    type
        The registered class.

    Raises
    ------
    ValueError
        ``kind`` is not registered and not built in; the message names it and the known
        kinds.
    """
    if isinstance(kind, str):
        if kind not in _CLASSES and kind in BUILTIN_KINDS:
            importlib.import_module(BUILTIN_KINDS[kind])
        if kind in _CLASSES:
            return _CLASSES[kind]
    raise ValueError(f"unknown prior kind '{kind}'; the known kinds are {', '.join(kinds())}")
