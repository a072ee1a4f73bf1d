"""Plain JSON data of the detector's small frozen values, driven by their fields and annotations.

Every value the detector keeps between bins and runs (:mod:`monitor.detection.state` and what it
holds) is a frozen dataclass of numbers, strings, booleans, ``None``, tuples, plain JSON
mappings and other such dataclasses. :func:`to_plain` turns one into JSON-ready data (a
dataclass into an object keyed by its field names, in field order; a tuple into a list) and
:func:`from_plain` rebuilds it from the annotations of its fields. Non-finite floats, which JSON
cannot hold, are written as the strings ``"inf"``, ``"-inf"`` and ``"nan"``, so the round trip is
lossless.

Supported annotations: ``int``, ``float``, ``str``, ``bool``, ``dict`` (plain JSON data, kept as
it is), ``tuple[T, ...]``, ``tuple[T1, T2, ...]``, ``T | None`` and frozen dataclasses of these.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing

__all__ = ["to_plain", "from_plain", "PlainData"]

_NON_FINITE = {"inf": math.inf, "-inf": -math.inf, "nan": math.nan}


@functools.cache
def _field_types(cls: type) -> tuple[tuple[str, object], ...]:
    """``(name, annotation)`` of the init fields of a dataclass, annotations resolved."""
    hints = typing.get_type_hints(cls)
    return tuple((f.name, hints[f.name]) for f in dataclasses.fields(cls) if f.init)


def _optional(annotation) -> object | None:
    """``T`` of ``T | None`` (None for any other annotation)."""
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        if len(args) != 1:
            raise TypeError(f"unsupported union {annotation!r}: only T | None")
        return args[0]
    return None


def _encode(value, annotation):
    inner = _optional(annotation)
    if inner is not None:
        return None if value is None else _encode(value, inner)
    if dataclasses.is_dataclass(annotation):
        return {name: _encode(getattr(value, name), hint) for name, hint in _field_types(annotation)}
    if annotation is float:
        value = float(value)
        return value if math.isfinite(value) else ("nan" if math.isnan(value) else "inf" if value > 0 else "-inf")
    if annotation in (int, str, bool):
        return annotation(value)
    if annotation is dict:
        return value
    if typing.get_origin(annotation) is tuple:
        return [_encode(v, hint) for v, hint in zip(value, _item_types(annotation, len(value)), strict=True)]
    raise TypeError(f"unsupported annotation {annotation!r}")


def _decode(data, annotation):
    inner = _optional(annotation)
    if inner is not None:
        return None if data is None else _decode(data, inner)
    if dataclasses.is_dataclass(annotation):
        if not isinstance(data, dict):
            raise TypeError(f"{annotation.__name__} is a JSON object, not {type(data).__name__}")
        return annotation(**{name: _decode(data[name], hint) for name, hint in _field_types(annotation)})
    if annotation is float:
        return _NON_FINITE[data] if isinstance(data, str) else float(data)
    if annotation in (int, str, bool):
        return annotation(data)
    if annotation is dict:
        if not isinstance(data, dict):
            raise TypeError(f"expected a JSON object, not {type(data).__name__}")
        return data
    if typing.get_origin(annotation) is tuple:
        if not isinstance(data, list):
            raise TypeError(f"expected a JSON array, not {type(data).__name__}")
        return tuple(_decode(v, hint) for v, hint in zip(data, _item_types(annotation, len(data)), strict=True))
    raise TypeError(f"unsupported annotation {annotation!r}")


def _item_types(annotation, n: int) -> tuple:
    """Annotations of the ``n`` items of a tuple annotated ``annotation``."""
    args = typing.get_args(annotation)
    if len(args) == 2 and args[1] is Ellipsis:
        return (args[0],) * n
    if len(args) != n:
        raise ValueError(f"{annotation!r} holds {len(args)} items, not {n}")
    return args


def to_plain(value) -> dict:
    """JSON-ready data of a dataclass instance (see the module docstring)."""
    return _encode(value, type(value))


def from_plain(cls: type, data: dict):
    """Inverse of :func:`to_plain`: an instance of the dataclass ``cls``.

    Raises
    ------
    KeyError, TypeError, ValueError
        When ``data`` lacks a field or holds a value of another shape.
    """
    return _decode(data, cls)


class PlainData:
    """Mixin of frozen dataclasses: ``to_dict`` and ``from_dict`` through :func:`to_plain` and :func:`from_plain`."""

    __slots__ = ()

    def to_dict(self) -> dict:
        """Plain data (JSON-ready; see :mod:`monitor.detection.codec`)."""
        return to_plain(self)

    @classmethod
    def from_dict(cls, data: dict):
        """Inverse of :meth:`to_dict`."""
        return from_plain(cls, data)
