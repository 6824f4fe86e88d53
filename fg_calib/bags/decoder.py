"""Deserialising raw messages with the bag's own definitions, filling in the ones it lacks."""

from __future__ import annotations

from typing import Any

from rosbags.highlevel import AnyReader
from rosbags.interfaces import Nodetype
from rosbags.typesys.store import Typestore

from fg_calib.bags.msgtypes import (
    base_store,
    fields_of,
    register_msgs,
    shared_base_store,
    sub_type,
    thesis_msgs,
)


def _dependencies(store: Typestore, typename: str) -> set[str]:
    """`typename` and every message type it contains, transitively, as far as `store` knows."""
    seen: set[str] = set()
    todo = [typename]
    while todo:
        name = todo.pop()
        if name in seen or name not in store.fielddefs:
            continue
        seen.add(name)
        for desc in fields_of(store, name).values():
            inner = desc[1][0] if desc[0] in (Nodetype.ARRAY, Nodetype.SEQUENCE) else desc
            if (sub := sub_type(inner)) is not None:
                todo.append(sub)
    return seen


def _adopt(target: Typestore, source: Typestore, typename: str) -> None:
    """Register `typename` from `source` in `target`, keeping types `target` already has."""
    missing = _dependencies(source, typename) - target.fielddefs.keys()
    target.register({name: source.fielddefs[name] for name in missing})


_STORES: dict[tuple[Any, ...], Typestore] = {}
_STORES_KEPT = 8


def _shared_store(reader: AnyReader) -> Typestore:
    """The reader's typestore, or an earlier bag's built from the very same definitions.

    A typestore generates and compiles each message type's deserialiser on first use (~40 ms a
    bag for the types we read); a dataset of many bags recorded alike shares them. The key is
    every connection's type, definition text and digest, so any difference gives its own store.
    """
    key = (bool(reader.is2), tuple(sorted({(c.msgtype, str(c.msgdef.format), c.msgdef.data, c.digest)
                                           for c in reader.connections})))
    store = _STORES.get(key)
    if store is None:
        if len(_STORES) >= _STORES_KEPT:
            _STORES.pop(next(iter(_STORES)))
        store = _STORES[key] = reader.typestore
    return store


class Decoder:
    """Deserialises raw messages, filling in types the bag does not define.

    A bag that stores definitions for some types only (or none: rosbag2 sqlite3 before Iron)
    gets the builtin/vision_msgs definitions, and the thesis shape under the bag's own package
    name. Without a definition we cannot know whether a thesis array has a header, so both
    variants are kept and the one that parses the bytes exactly wins.
    """

    def __init__(self, reader: AnyReader, msgtypes: set[str]) -> None:
        self.is2 = bool(reader.is2)
        self.store: Typestore = _shared_store(reader)
        self.alternates: dict[str, list[Typestore]] = {}
        base = shared_base_store(not self.is2)
        for msgtype in sorted(msgtypes - self.store.fielddefs.keys()):
            if msgtype in base.fielddefs:
                _adopt(self.store, base, msgtype)
            elif msgtype.endswith("/msg/DetectedObjectArray"):
                self._guess_thesis(msgtype)

    def _guess_thesis(self, msgtype: str) -> None:
        package = msgtype.split("/")[0]
        variants = []
        for header in (True, False):
            store = base_store(not self.is2)
            register_msgs(store, thesis_msgs(package, header))
            variants.append(store)
        _adopt(self.store, variants[0], msgtype)
        self.alternates[msgtype] = variants

    def _decode(self, store: Typestore, raw: bytes, msgtype: str) -> object:
        if self.is2:
            return store.deserialize_cdr(raw, msgtype)
        return store.deserialize_ros1(raw, msgtype)

    def __call__(self, raw: bytes, msgtype: str) -> object:
        candidates = self.alternates.get(msgtype)
        if not candidates:
            return self._decode(self.store, raw, msgtype)
        for i, store in enumerate(candidates):
            try:
                msg = self._decode(store, raw, msgtype)
            except Exception:
                if i == len(candidates) - 1:
                    raise
                continue
            if i:  # the next message most likely has the same layout
                candidates.insert(0, candidates.pop(i))
            return msg
        raise AssertionError("unreachable")
