"""Merging bags message by message (``fgcalib export-bag``): a recording with some topics replaced.

Every message is copied as its serialised bytes under its own connection (type, definition, md5 or
RIHS01 hash, callerid, latching, QoS), so a topic fg_calib does not understand (images, point
clouds) comes out exactly as recorded. Like BagWriter, the bag is assembled beside ``out`` and
renamed into place only when complete.
"""

from __future__ import annotations

import contextlib
import shutil
import tempfile
from collections.abc import Collection
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rosbags.interfaces import Connection, ConnectionExtRosbag1, ConnectionExtRosbag2
from rosbags.rosbag1 import Writer as Writer1

if TYPE_CHECKING:  # rosbags.rosbag2 (MCAP, sqlite3) and highlevel are imported when merging: ≈ 50 ms
    from rosbags.rosbag2 import Writer as Writer2

from fg_calib.bags.msgtypes import shared_base_store
from fg_calib.bags.records import BagError, describe_error

_ROS2_VERSION: Any = 8  # as BagWriter: the newest metadata version that ROS 2 before Kilted reads


def _add(writer: Writer1 | Writer2, conn: Connection) -> Connection:
    """``conn`` of a source bag as a connection of ``writer``, with the same definition and options."""
    msgdef = conn.msgdef.data or None
    if isinstance(writer, Writer1):
        ext1 = conn.ext if isinstance(conn.ext, ConnectionExtRosbag1) else None
        return writer.add_connection(conn.topic, conn.msgtype, msgdef=msgdef, md5sum=conn.digest or None,
                                     callerid=ext1.callerid if ext1 else None,
                                     latching=ext1.latching if ext1 else None,
                                     typestore=None if msgdef else shared_base_store(True))
    ext2 = conn.ext if isinstance(conn.ext, ConnectionExtRosbag2) else None
    return writer.add_connection(conn.topic, conn.msgtype, msgdef=msgdef,
                                 rihs01=(conn.digest or None) if msgdef else None,
                                 typestore=None if msgdef else shared_base_store(False),
                                 serialization_format=ext2.serialization_format if ext2 else "cdr",
                                 offered_qos_profiles=ext2.offered_qos_profiles if ext2 else ())


def _key(conn: Connection) -> tuple[object, ...]:
    return (conn.topic, conn.msgtype, conn.digest, repr(conn.ext))


def merge_bags(base: Path, drop: Collection[str], extra: Path, out: Path, storage: str) -> int:
    """Write ``out`` with the messages of ``base`` but those on the topics ``drop``, and all messages of
    ``extra`` (same format), in record-time order; returns the number of messages written.

    ``storage``: 'ros1', 'sqlite3' or 'mcap' (``out`` ends in .bag for ROS 1). Raises BagError when
    ``out`` exists (bags are never overwritten) or a bag cannot be read or written."""
    out = Path(out)
    if out.exists() or out.is_symlink():
        raise BagError(f"bag {out}: exists already; choose another output path or delete it (bags are never "
                       "overwritten)", file=out)
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    inner = staging / out.name
    written = 0
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2

    try:
        writer: Writer1 | Writer2
        if storage == "ros1":
            writer = Writer1(inner)
        else:
            plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
            writer = Writer2(inner, version=_ROS2_VERSION, storage_plugin=plugin)
        try:
            reader = AnyReader([Path(base), Path(extra)], default_typestore=shared_base_store(storage == "ros1"))
            reader.open()
        except Exception as err:
            raise BagError(f"bag {base}: cannot open it ({describe_error(err)})", file=base) from err
        try:
            writer.open()
            conns: dict[tuple[object, ...], Connection] = {}
            # a connection's owner is the ROS 1 reader, or the ROS 2 folder's: both know their path
            extra_path = Path(str(reader.readers[1].path))
            wanted = [c for c in reader.connections
                      if c.topic not in drop or Path(str(getattr(c.owner, "path", ""))) == extra_path]
            for conn, stamp, raw in reader.messages(connections=wanted):
                if (target := conns.get(_key(conn))) is None:
                    target = conns[_key(conn)] = _add(writer, conn)
                writer.write(target, stamp, raw)
                written += 1
            writer.close()
        finally:
            with contextlib.suppress(Exception):  # read-only: closing cannot lose data
                reader.close()
        inner.rename(out)
    except BagError:
        raise
    except Exception as err:
        raise BagError(f"bag {out}: writing it failed ({describe_error(err)})", file=out) from err
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return written

