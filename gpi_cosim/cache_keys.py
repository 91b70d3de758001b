"""Cache keys that tell apart every two values a computation can tell apart: :func:`exact_key`.

A dict (or ``functools.lru_cache``) finds an entry by ``==``, and ``0.0 == -0.0``: two
nominal models whose parameters differ only in the sign of a zero are equal, and so share
one cached entry, though ``1 / c``, ``atan2(c, -1)`` or a copied ``-c`` tell them apart
(and their C, which prints each value as its literal, differs). A NaN is unequal to
itself, so a key holding one is found only by the very same object. The caches of what
is computed from numbers (a model's C terms, a traced law, a run's grid and reference)
key by :func:`exact_key` instead: each float by its 64 bits, so that -0.0 and 0.0 differ
and a NaN finds its entry, and each number with its type, as ``1``, ``1.0`` and ``True``
are equal too.

Imports: nothing of gpi_cosim.
"""

from __future__ import annotations

import dataclasses
import struct
from collections.abc import Hashable, Mapping
from numbers import Integral, Number

_DOUBLE = struct.Struct("<d")
#: The compared fields of each hashable dataclass type :func:`exact_key` has keyed.
_FIELDS: dict[type, tuple[str, ...]] = {}


def exact_key(value) -> Hashable:
    """A hashable key of ``value`` that equals another's only if every number in them has
    the same type and the same bits.

    Floats (a subclass too: numpy's ``float64``) are keyed by their IEEE 754 bytes,
    complex numbers by both parts', another numpy scalar by its bytes, integers and bools
    by their type and value; tuples,
    lists, dicts, sets and dataclass instances (a frozen nominal model, the loop's
    options) by their items or their compared fields, key by key. Any other value (a
    string, a class, an object of its own equality) is its own key.

    Parameters
    ----------
    value : object
        What a cached result is computed from.

    Returns
    -------
    hashable

    Raises
    ------
    TypeError
        If the value, or a part of it that is no container of the kinds above, cannot
        be hashed (a dataclass that is not frozen, whose fields may change): the caller
        then computes without its cache, as for an unhashable value.

    Examples
    --------
    >>> exact_key(0.0) == exact_key(-0.0), exact_key(float("nan")) == exact_key(float("nan"))
    (False, True)
    >>> exact_key((1, 1.0)) == exact_key((1.0, 1))
    False
    """
    kind = type(value)  # the common types first, by identity: a key is made every run
    if kind is float:
        return float, _DOUBLE.pack(value)
    if kind is str or value is None:
        return value
    if kind is int or kind is bool:
        return kind, value
    if kind is tuple:
        return tuple, tuple(map(exact_key, value))
    fields = _FIELDS.get(kind)
    if fields is not None:  # a frozen dataclass seen before
        return kind, tuple(exact_key(getattr(value, name)) for name in fields)
    return _general_key(value)


def _general_key(value) -> Hashable:
    """:func:`exact_key` of a value of any other type (the fields of a frozen dataclass's
    type kept in :data:`_FIELDS` for the next)."""
    if isinstance(value, float):
        return type(value), _DOUBLE.pack(value)
    if isinstance(value, complex):
        return type(value), _DOUBLE.pack(value.real), _DOUBLE.pack(value.imag)
    if isinstance(value, Integral):  # bool and numpy integers too, each its own type
        return type(value), int(value)
    if isinstance(value, Number) and callable(getattr(value, "tobytes", None)):
        return type(value), value.tobytes()  # a numpy float32, float16 or complex scalar
    if isinstance(value, (str, bytes)) or value is None:
        return value
    if isinstance(value, (tuple, list)):
        return type(value), tuple(exact_key(item) for item in value)
    if isinstance(value, Mapping):
        return type(value), tuple((exact_key(k), exact_key(v)) for k, v in value.items())
    if isinstance(value, (set, frozenset)):
        return type(value), frozenset(exact_key(item) for item in value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type) and \
            value.__dataclass_params__.eq:  # compared by its fields
        if type(value).__hash__ is None:
            raise TypeError(f"unhashable type: {type(value).__name__!r}")
        fields = _FIELDS[type(value)] = tuple(field.name for field in
                                              dataclasses.fields(value) if field.compare)
        return type(value), tuple(exact_key(getattr(value, name)) for name in fields)
    hash(value)
    return value
