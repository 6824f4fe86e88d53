"""Where the robot's joints and their ``<origin>`` tags sit in a URDF's text, to edit it in place.

calibrated.urdf is the input URDF with only the calibrated origins' numbers replaced (docs/outputs.md,
"calibrated.urdf"): re-serialising a parsed tree would rename ``xacro:`` prefixes, turn CDATA into
escaped text and reflow the file. So this is a small XML scanner that yields start tags with the
character spans of their attribute values; comments, CDATA, processing instructions and the doctype
are skipped whole, so a ``<joint>`` inside a comment or CDATA is never touched. Like yourdfpy (and
urdfdom), only the ``<joint>`` elements directly under ``<robot>`` are the robot's joints: the
``<joint>`` of a ``<transmission>`` or ``<ros2_control>`` block is not. The text must already be
well-formed XML (robot.py checks it with ElementTree first).
"""

from __future__ import annotations

import html
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

_START = re.compile(r"""<([^\s/>!?]+)((?:\s+[^\s/>=]+\s*=\s*(?:"[^"]*"|'[^']*'))*)\s*(/?)>""")
_ATTR = re.compile(r"""([^\s/>=]+)\s*=\s*(?:"([^"]*)"|'([^']*)')""")
_END = re.compile(r"</[^\s>]+\s*>")
_SKIPPED = (("<!--", "-->"), ("<![CDATA[", "]]>"), ("<?", "?>"))


def quoteattr(value: str) -> str:
    """``value`` as a quoted XML attribute value, exactly as ``xml.sax.saxutils.quoteattr`` writes it
    (``&<>`` and newline, return, tab escaped; single quotes when the value holds a double quote and no
    single one): that module imports urllib.request, http.client and ssl (≈ 30 ms of every run)."""
    data = value.replace("&", "&amp;").replace(">", "&gt;").replace("<", "&lt;")
    data = data.replace("\n", "&#10;").replace("\r", "&#13;").replace("\t", "&#9;")
    if '"' not in data:
        return f'"{data}"'
    if "'" not in data:
        return f"'{data}'"
    return '"' + data.replace('"', "&quot;") + '"'


class ScanError(ValueError):
    """The text is not the well-formed XML the scanner expects (robot.py turns it into a RobotError)."""


@dataclass(frozen=True)
class Attr:
    value: str  # as a parser reports it (entities resolved, tabs and newlines as spaces)
    start: int  # span of the raw value between the quotes
    end: int


@dataclass(frozen=True)
class Tag:
    name: str  # qualified, as written (``xacro:joint`` is not ``joint``)
    depth: int  # 0 for the root element
    start: int  # span of the whole start tag
    end: int
    attrs_end: int  # after the last attribute: where a new attribute goes
    self_closing: bool
    attrs: dict[str, Attr]


@dataclass(frozen=True)
class JointText:
    """A top-level ``<joint>`` and the first ``<origin>`` directly inside it (None: it has none)."""

    tag: Tag
    origin: Tag | None


def _attr_value(raw: str) -> str:
    return html.unescape(re.sub(r"[\t\n\r]", " ", raw))


def tags(text: str) -> Iterator[Tag]:
    """Every start tag of ``text`` in order, with its depth."""
    i, depth = 0, 0
    while (lt := text.find("<", i)) >= 0:
        for opening, closing in _SKIPPED:
            if text.startswith(opening, lt):
                j = text.find(closing, lt + len(opening))
                if j < 0:
                    raise ScanError(f"unterminated {opening} at offset {lt}")
                i = j + len(closing)
                break
        else:
            if text.startswith("<!", lt):  # <!DOCTYPE ...>, possibly with an internal subset [...]
                bracket, close = text.find("[", lt), text.find(">", lt)
                if 0 <= bracket < close:
                    close = text.find(">", text.find("]", bracket))
                if close < 0:
                    raise ScanError(f"unterminated <! at offset {lt}")
                i = close + 1
            elif text.startswith("</", lt):
                m = _END.match(text, lt)
                if m is None:
                    raise ScanError(f"malformed end tag at offset {lt}")
                depth -= 1
                i = m.end()
            else:
                m = _START.match(text, lt)
                if m is None:
                    raise ScanError(f"malformed start tag at offset {lt}")
                attrs = {}
                for a in _ATTR.finditer(text, m.start(2), m.end(2)):
                    group = 2 if a.group(2) is not None else 3
                    attrs[a.group(1)] = Attr(_attr_value(a.group(group)), a.start(group), a.end(group))
                closed = m.group(3) == "/"
                yield Tag(m.group(1), depth, m.start(), m.end(), m.end(2), closed, attrs)
                if not closed:
                    depth += 1
                i = m.end()


def top_level_joints(text: str) -> dict[str, JointText]:
    """The robot's joints by name: the ``<joint>`` elements that are children of the root element."""
    joints: dict[str, JointText] = {}
    current: str | None = None  # the name of the top-level joint the scanner is inside
    for tag in tags(text):
        if tag.depth == 1:
            current = None
            if tag.name == "joint" and "name" in tag.attrs:
                current = tag.attrs["name"].value
                joints.setdefault(current, JointText(tag, None))
        elif tag.depth == 2 and current is not None and tag.name == "origin" and joints[current].origin is None:
            joints[current] = JointText(joints[current].tag, tag)
    return joints


def root_tag(text: str) -> Tag:
    for tag in tags(text):
        return tag
    raise ScanError("no element")


def newline(text: str) -> str:
    """The text's line ending, for inserted lines."""
    return "\r\n" if "\r\n" in text else "\n"


def child_indent(text: str, tag: Tag, step: str = "  ") -> str:
    """The indentation of the line after ``tag`` (where a new first child goes), else the tag's own plus ``step``."""
    after = re.match(r"[ \t]*\r?\n([ \t]*)<", text[tag.end:])
    if after:
        return after.group(1)
    line_start = text.rfind("\n", 0, tag.start) + 1
    own = re.match(r"[ \t]*", text[line_start:tag.start])
    return (own.group(0) if own else "") + step


def apply(text: str, edits: Sequence[tuple[int, int, str]]) -> str:
    """``text`` with each span ``[start, end)`` replaced (spans may not overlap; an insertion has start == end)."""
    out, pos = [], 0
    for start, end, new in sorted(edits, key=lambda e: (e[0], e[1])):
        if start < pos:
            raise ValueError(f"overlapping edits at offset {start}")
        out += [text[pos:start], new]
        pos = end
    out.append(text[pos:])
    return "".join(out)
