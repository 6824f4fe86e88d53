"""Deserialising raw messages with the bag's own definitions, filling in the ones it lacks."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol

from rosbags.interfaces import Connection, MessageDefinitionFormat, Nodetype
from rosbags.typesys import Stores, TypesysError, get_types_from_idl, get_types_from_msg, get_typestore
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


class OpenReader(Protocol):
    """What the decoder needs of an open bag (our OpenBag, or rosbags' AnyReader)."""

    is2: bool
    connections: list[Connection]
    typestore: Typestore


_STORES: dict[tuple[Any, ...], Typestore] = {}
_STORES_KEPT = 8


def _definitions_key(is2: bool, connections: Sequence[Connection]) -> tuple[Any, ...]:
    """Every connection's type, definition text and digest: any difference gives its own store."""
    return (bool(is2), tuple(sorted({(c.msgtype, str(c.msgdef.format), c.msgdef.data, c.digest)
                                     for c in connections})))


def _keep(key: tuple[Any, ...], store: Typestore) -> Typestore:
    if len(_STORES) >= _STORES_KEPT:
        _STORES.pop(next(iter(_STORES)))
    _STORES[key] = store
    return store


def _shared_store(reader: OpenReader) -> Typestore:
    """The reader's typestore, or an earlier bag's built from the very same definitions.

    A typestore generates and compiles each message type's deserialiser on first use (~40 ms a
    bag for the types we read); a dataset of many bags recorded alike shares them.
    """
    key = _definitions_key(reader.is2, reader.connections)
    return _STORES.get(key) or _keep(key, reader.typestore)


def bag_typestore(is2: bool, connections: Sequence[Connection],
                  default: Callable[[], Typestore] | None) -> Typestore:
    """The typestore of a bag's own message definitions, as rosbags' AnyReader builds it when it opens
    a bag (each connection's .msg or .idl text parsed, the digests checked; the types of ``default()``
    when the bag stores no definitions: called only then, a builtin typestore takes ≈ 0.15 s to load),
    built once per distinct set of definitions and shared by the bags that
    have the same (the key of ``_shared_store``): parsing the definitions took ≈ 35 ms a bag, most of
    reading a small bag. Raises TypesysError for definitions that do not parse or do not match their
    digest (rosbags' messages)."""
    key = _definitions_key(is2, connections)
    if (store := _STORES.get(key)) is not None:
        return store
    typs: dict[str, Any] = {}
    digests: dict[str, str] = {}
    defined = [c for c in connections if c.msgdef.format != MessageDefinitionFormat.NONE]
    for c in defined:
        if c.msgdef.format == MessageDefinitionFormat.MSG:
            typs.update(get_types_from_msg(c.msgdef.data, c.msgtype))
        else:  # IDL: one definition, or several, each after a separator line and an "IDL: name" line
            sep = "=" * 80 + "\n"
            parts = c.msgdef.data.split(sep)[1:] if c.msgdef.data.startswith(f"{sep}IDL: ") else None
            for idl in ([p.split("\n", 1)[1] for p in parts] if parts is not None else [c.msgdef.data]):
                typs.update(get_types_from_idl(idl))
        if c.digest:
            digests[c.msgtype] = c.digest
    if connections and not defined:
        if default is None:
            raise TypesysError("Bag contains no type definitions.")
        typs.update(default().fielddefs)
    store = get_typestore(Stores.EMPTY)
    store.register(typs)
    for msgtype, digest in digests.items():
        have = store.hash_rihs01(msgtype) if is2 else store.generate_msgdef(msgtype)[1]
        if have != digest:
            raise TypesysError(f"Message type {msgtype!r} hash mismatch {have} != {digest}")
    return _keep(key, store)


class Decoder:
    """Deserialises raw messages, filling in types the bag does not define.

    A bag that stores definitions for some types only (or none: rosbag2 sqlite3 before Iron)
    gets the builtin/vision_msgs definitions, and the thesis shape under the bag's own package
    name. Without a definition we cannot know whether a thesis array has a header, so both
    variants are kept and the one that parses the bytes exactly wins.
    """

    def __init__(self, reader: OpenReader, msgtypes: set[str]) -> None:
        self.is2 = bool(reader.is2)
        self.store: Typestore = _shared_store(reader)
        self.alternates: dict[str, list[Typestore]] = {}
        for msgtype in sorted(msgtypes - self.store.fielddefs.keys()):  # none when the bag defines them all
            base = shared_base_store(not self.is2)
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
