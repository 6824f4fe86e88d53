"""ROS 1 message definitions as a ROS 1 (noetic) system has them: full text and md5.

A ROS 1 connection carries the type's md5 and its full definition text. A subscriber drops a
connection whose md5 differs from its own, and `rosbag check` reports a migration for a definition
text that differs from the installed one (comments included). So the texts here are the noetic
packages' .msg files verbatim (``msg/<package>/<Type>.msg``), and full text and md5 are computed
the way genmsg does (gentools.compute_full_text / compute_md5), not from rosbags' comment-free
reconstruction.
"""

from __future__ import annotations

import functools
import hashlib
import re
from collections.abc import Mapping
from importlib import resources

_BUILTIN = {
    "bool", "byte", "char", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64",
    "float32", "float64", "string", "time", "duration",
}
_SEPARATOR = "=" * 80 + "\n"
_ARRAY = re.compile(r"\[\d*\]$")


@functools.cache
def packaged_text(ros1_type: str) -> str:
    """The verbatim .msg text of a noetic type that fg_calib ships ('pkg/Type')."""
    package, name = ros1_type.split("/")
    return (resources.files("fg_calib.bags") / "msg" / package / f"{name}.msg").read_text(encoding="utf-8")


def _resolve(field_type: str, package: str) -> str:
    if field_type == "Header":
        return "std_msgs/Header"
    return field_type if "/" in field_type else f"{package}/{field_type}"


def _parse(text: str) -> tuple[list[str], list[tuple[str, str]]]:
    """(constants as genmsg's md5 text writes them, fields (type, name)) of a .msg text, in file order."""
    constants: list[str] = []
    fields: list[tuple[str, str]] = []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        field_type, rest = line.split(None, 1)
        if field_type == "string" and "=" in raw:  # a string constant is everything after '=', '#' included
            name, value = raw.split("=", 1)
            constants.append(f"string {name.split(None, 1)[1].strip()}={value.strip()}")
        elif "=" in rest:
            name, value = rest.split("=", 1)
            constants.append(f"{field_type} {name.strip()}={value.strip()}")
        else:
            fields.append((field_type, rest.strip()))
    return constants, fields


class Ros1Definitions:
    """Full text and md5 of ROS 1 types: the shipped noetic texts plus `extra` ({'pkg/Type': .msg text})."""

    def __init__(self, extra: Mapping[str, str] | None = None) -> None:
        self._extra = dict(extra or {})

    def text(self, ros1_type: str) -> str:
        if ros1_type in self._extra:
            return self._extra[ros1_type]
        return packaged_text(ros1_type)

    def _depends(self, ros1_type: str) -> list[str]:
        """First-order message dependencies in field order (genmsg's load_msg_depends)."""
        package = ros1_type.split("/")[0]
        out: list[str] = []
        for field_type, _ in _parse(self.text(ros1_type))[1]:
            bare = _ARRAY.sub("", field_type)
            if bare in _BUILTIN:
                continue
            resolved = _resolve(bare, package)
            if resolved not in out:
                out.append(resolved)
        return out

    def _all_depends(self, ros1_type: str) -> list[str]:
        out: list[str] = []
        for dep in self._depends(ros1_type):
            out.append(dep)
            out.extend(self._all_depends(dep))
        return list(dict.fromkeys(out))

    def full_text(self, ros1_type: str) -> str:
        """genmsg.gentools.compute_full_text: the type's text, then each dependency's under `MSG: pkg/Type`."""
        parts = [self.text(ros1_type), "\n"]
        for dep in self._all_depends(ros1_type):
            parts += [_SEPARATOR, f"MSG: {dep}\n", self.text(dep), "\n"]
        return "".join(parts)[:-1]

    def md5(self, ros1_type: str) -> str:
        """genmsg.gentools.compute_md5: constants, then fields, a nested type replaced by its md5."""
        package = ros1_type.split("/")[0]
        constants, fields = _parse(self.text(ros1_type))
        lines = list(constants)
        for field_type, name in fields:
            bare = _ARRAY.sub("", field_type)
            if bare in _BUILTIN:
                lines.append(f"{field_type} {name}")
            else:
                lines.append(f"{self.md5(_resolve(bare, package))} {name}")
        return hashlib.md5("\n".join(lines).encode()).hexdigest()


def ros1_name(msgtype: str) -> str:
    """'pkg/msg/Type' -> 'pkg/Type'."""
    return msgtype.replace("/msg/", "/")
