"""Tables derived from a bridge or a train, built once per object.

vbi_core.scenario builds each distinct bridge and train once and shares the
objects, so every crossing of a campaign gets the same ones; what each crossing
derived from them again (the mode shapes at the output stations, the deck grids
of the assessment, the train's padded layout) is kept here, beside the object it
came from.  Entries hold the object itself, so an id is never reused while its
entry lives; their arrays are made read-only, since every run shares them."""

from __future__ import annotations

import dataclasses
import weakref
from collections import OrderedDict

import numpy as np

__all__ = ["ObjectCache", "per_object", "per_object_for_life"]

#: entries kept (a few kinds for each of the bridges and trains vbi_core.scenario keeps)
CACHE_SIZE = 32


class ObjectCache:
    """Values built once per (objects by identity, plain values), the ``kept`` most recently used: an
    entry holds its objects, so that their ids are no other object's while it lives."""

    def __init__(self, kept: int):
        self.kept = kept
        self._entries: OrderedDict = OrderedDict()

    def get(self, objects: tuple, values: tuple, build):
        """``build()``, or what it gave for these objects and values."""
        key = (*map(id, objects), *values)
        hit = self._entries.get(key)
        if hit is not None and all(a is b for a, b in zip(hit[0], objects)):
            self._entries.move_to_end(key)
            return hit[1]
        value = build()
        self._entries[key] = (objects, value)
        while len(self._entries) > self.kept:
            self._entries.popitem(last=False)
        return value

    def clear(self) -> None:
        self._entries.clear()


_CACHE = ObjectCache(CACHE_SIZE)


def per_object(kind: str, obj, build):
    """``build(obj)``, once per (``kind``, object); the arrays in it read-only."""

    def made():
        value = build(obj)
        _freeze(value)
        return value

    return _CACHE.get((obj,), (kind,), made)


_FOR_LIFE: dict = {}


def per_object_for_life(kind: str, obj, build):
    """As :func:`per_object`, but kept for as long as ``obj`` lives, with no bound on the entries: for a
    table whose identity matters (arrays a compiled kernel compares by address: the samples of a lockstep
    batch share their condensed system's), which a bounded cache could drop and build anew."""
    key = (kind, id(obj))
    hit = _FOR_LIFE.get(key)
    if hit is not None:
        return hit
    value = build(obj)
    _freeze(value)
    _FOR_LIFE[key] = value
    weakref.finalize(obj, _FOR_LIFE.pop, key, None)  # before obj's id can be another object's
    return value


def _freeze(value, nested: bool = True) -> None:
    """Make the arrays of a table (an array, or a tuple, dict or dataclass of them) read-only;
    not those of a dataclass within (a layout's vehicles belong to the train)."""
    if isinstance(value, np.ndarray):
        value.setflags(write=False)
    elif isinstance(value, (tuple, list)):
        for v in value:
            _freeze(v, nested)
    elif isinstance(value, dict):
        for v in value.values():
            _freeze(v, nested)
    elif nested and dataclasses.is_dataclass(value) and not isinstance(value, type):
        for f in dataclasses.fields(value):
            _freeze(getattr(value, f.name), nested=False)
