"""The YAML -> frozen dataclass loader behind the config (config.py) and the scenario (sim/scenario.py).

:func:`build` makes a dataclass from a parsed YAML mapping: every key must be a field (an unknown key
is named with the closest known one, :func:`suggest`), every field without a default must be given,
and each value is converted to the field's type hint by :func:`convert` (bool, int, float (finite),
str, Path, Literal[...], X | Y | None, tuple[X, ...] from a list, dict[str, X] from a mapping, and
nested dataclasses). Every problem is raised as a :class:`~fg_calib.errors.SchemaError`
``KEY: REASON`` with the key path (``parameters[2].free[1]``, ``cameras[0].noise.sigma``); the
caller puts the file's name in front and raises its own layer's error (``InputError.in_file``).

Range checks are declared on the field, as metadata made by :func:`check`::

    sigma: float = field(default=0.005, metadata=check("> 0"))   # -> "noise.sigma: must be > 0, got -1.0"
    drop: float = field(default=0.0, metadata=check(">= 0", "<= 1", message="expected a probability in [0, 1]"))
    bags: tuple[BagConfig, ...] = field(metadata=check("non-empty", message="the list is empty: ..."))

A condition is ``"OP NUMBER"`` (OP one of ``>``, ``>=``, ``<``, ``<=``), which holds for any value
that is not a number (the ``"estimate"`` of ``float | Literal["estimate"]``, the ``[min, max]`` of
``int | tuple[int, ...]``: their other checks are the caller's), or ``"non-empty"`` for a list or
mapping. ``None`` (an optional field left empty) passes. The message, by default ``must be COND and
COND, got {value}``, may use ``{value}``. Checks run on the keys the file gives, right after their
value is converted, so errors come in field order; defaults are not checked (they are valid by
construction). Checks across fields (unique names, ``min <= max`` pairs) stay with the caller.

:func:`load_yaml` reads a YAML input file with bounded work: at most ``max_bytes`` (a config or a
scenario is a few kB: :data:`MAX_INPUT_BYTES`), at most :data:`MAX_ALIASES` aliases, and aliases that
add at most :data:`MAX_ALIAS_VALUES` values once expanded (a billion-laughs file is 90 nodes that
expand to 10^9), else :class:`YamlLimitError`. Aliases are not refused outright: PyYAML's own dumper
writes them for shared values, and anchors for repeated poses are a fair use.
"""

from __future__ import annotations

import difflib
import math
import operator
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import MISSING, dataclass, fields, is_dataclass
from pathlib import Path
from typing import Any, Literal, Union, get_args, get_origin

import yaml

from fg_calib.errors import SchemaError

_CHECK = "fg_calib.schema.check"  # the metadata key of a field's Check
_OPERATORS: dict[str, Callable[[Any, Any], bool]] = {">": operator.gt, ">=": operator.ge, "<": operator.lt,
                                                     "<=": operator.le}


def fail(where: str, msg: str) -> typing.NoReturn:
    """Raise ``WHERE: MSG`` (a SchemaError at key path ``where``)."""
    raise SchemaError(where, msg)


def suggest(key: str, known: list[str]) -> str:
    """`` (did you mean 'X'?)`` for the closest known key, else the list of known keys."""
    close = difflib.get_close_matches(key, known, n=1)
    return f" (did you mean {close[0]!r}?)" if close else f" (known keys: {', '.join(known)})"


@dataclass(frozen=True)
class Check:
    """Conditions a field's converted value must meet (see the module doc), and what to say if not."""

    conditions: tuple[str, ...]
    message: str

    def __post_init__(self) -> None:
        for c in self.conditions:  # a typo in a declaration fails at import, not on some user's file
            if c != "non-empty":
                op, _, bound = c.partition(" ")
                if op not in _OPERATORS:
                    raise ValueError(f"unknown check condition {c!r}")
                float(bound)

    def verify(self, value: Any, where: str) -> None:
        if value is not None and not all(_holds(c, value) for c in self.conditions):
            fail(where, self.message.format(value=value))


def _holds(condition: str, value: Any) -> bool:
    if condition == "non-empty":
        return not isinstance(value, (tuple, list, dict)) or len(value) > 0
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return True
    op, _, bound = condition.partition(" ")
    return _OPERATORS[op](value, float(bound))


def check(*conditions: str, message: str | None = None) -> Mapping[str, Check]:
    """Field metadata: the loader checks the field's value against ``conditions`` (see the module doc)."""
    return {_CHECK: Check(conditions, message or f"must be {' and '.join(conditions)}, got {{value}}")}


def _exponent_hint(value: Any) -> str:
    """YAML 1.1 (PyYAML) reads ``1e6`` or ``5e-3`` -- an exponent without a decimal point -- as text."""
    if isinstance(value, str):
        try:
            number = float(value)
        except ValueError:
            return ""
        if "e" in value.lower() and "." not in value and math.isfinite(number):
            mantissa, exponent = value.lower().split("e", 1)
            return f" (YAML reads {value} as text: write {mantissa}.0e{exponent})"
    return ""


def convert(value: Any, tp: Any, where: str) -> Any:
    """``value`` (parsed YAML) as type ``tp``; SchemaError at ``where`` if it is not one."""
    origin = get_origin(tp)
    if origin in (Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        alternatives = [a for a in args if a is not type(None)]
        if len(alternatives) == 1:  # X | None: X's own error, with its full key path
            return convert(value, alternatives[0], where)
        errors = []
        for a in alternatives:
            try:
                return convert(value, a, where)
            except SchemaError as err:
                errors.append(err.detail)
        fail(where, " or ".join(errors))
    if origin is Literal:
        choices = get_args(tp)
        if value not in choices:
            fail(where, f"{value!r} is not one of {', '.join(map(str, choices))}")
        return value
    if origin is tuple:
        (item,) = get_args(tp)[:1]
        if isinstance(value, str) or not isinstance(value, list):
            fail(where, f"expected a list, got {type(value).__name__}")
        return tuple(convert(v, item, f"{where}[{i}]") for i, v in enumerate(value))
    if origin is dict:
        _, item = get_args(tp)
        if not isinstance(value, dict):
            fail(where, f"expected a mapping, got {type(value).__name__}")
        return {str(k): convert(v, item, f"{where}.{k}") for k, v in value.items()}
    if is_dataclass(tp):
        return build(value, tp, where)
    if tp is bool:
        if not isinstance(value, bool):
            fail(where, f"expected true or false, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            fail(where, f"expected a number, got {value!r}" + _exponent_hint(value))
        if not math.isfinite(value):
            fail(where, f"expected a finite number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            fail(where, f"expected an integer, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            fail(where, f"expected a string, got {value!r}")
        return value
    if tp is Path:
        if not isinstance(value, str):
            fail(where, f"expected a path, got {value!r}")
        return Path(value)
    raise TypeError(f"unsupported config type {tp}")  # a schema bug, not user input


def build(value: Any, cls: Any, where: str, skip: tuple[str, ...] = (),
          extra: dict[str, Any] | None = None) -> Any:
    """Build ``cls`` from a mapping; ``skip`` fields are not read from it (``extra`` supplies them)."""
    if not isinstance(value, dict):
        fail(where or "config", f"expected a mapping, got {type(value).__name__}")
    hints = typing.get_type_hints(cls)
    known = [f.name for f in fields(cls) if f.name not in skip]
    for key in value:
        if key not in known:
            fail(f"{where}.{key}" if where else str(key), "unknown key" + suggest(str(key), known))
    kwargs = {}
    for f in fields(cls):
        if f.name in skip:
            continue
        path = f"{where}.{f.name}" if where else f.name
        if f.name in value:
            kwargs[f.name] = convert(value[f.name], hints[f.name], path)
            if _CHECK in f.metadata:
                f.metadata[_CHECK].verify(kwargs[f.name], path)
        elif f.default is MISSING and f.default_factory is MISSING:
            fail(path, "required key is missing")
    return cls(**kwargs, **(extra or {}))


# -- bounded YAML reading ------------------------------------------------------------------------

MAX_INPUT_BYTES = 10_000_000  # a config or scenario: 2,000 explicit scenes of 10 poses are ~1.5 MB
MAX_ALIASES = 10_000
MAX_ALIAS_VALUES = 1_000_000  # values the aliases may add to the document once expanded


class YamlLimitError(yaml.YAMLError):
    """A YAML input asks for more work than fg_calib does for one (size, aliases, nesting); a
    YAMLError, so that a caller's "not valid YAML" handling also covers it."""


class _BoundedLoader(yaml.SafeLoader):
    """SafeLoader that counts the nodes and aliases it composes (refusing past MAX_ALIASES)."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self.nodes = 0
        self.aliases = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        self.nodes += 1
        if self.check_event(yaml.AliasEvent):
            self.aliases += 1
            if self.aliases > MAX_ALIASES:
                raise YamlLimitError(f"too many YAML aliases (more than {MAX_ALIASES:,}): write the values out "
                                     "instead of repeating *aliases")
        return super().compose_node(parent, index)


def expanded_size(node: yaml.Node, limit: int) -> int:
    """The number of values ``node`` stands for with every alias expanded, counted up to ``limit + 1``
    (so the walk costs at most that many steps, also for a recursive alias)."""
    count, stack = 0, [node]
    while stack and count <= limit:
        n = stack.pop()
        count += 1
        if isinstance(n, yaml.SequenceNode):
            stack.extend(n.value)
        elif isinstance(n, yaml.MappingNode):
            stack.extend(item for pair in n.value for item in pair)
    return count


def parse_yaml(text: str) -> Any:
    """``yaml.safe_load(text)`` with aliases and nesting bounded (YamlLimitError, see the module doc)."""
    loader = _BoundedLoader(text)
    try:
        try:
            node = loader.get_single_node()
        except RecursionError:  # the composer recurses once per nesting level
            raise YamlLimitError("the YAML is nested too deeply (thousands of levels): no input of "
                                 "fg_calib nests more than a few levels") from None
        if node is None:
            return None
        if loader.aliases:
            limit = loader.nodes + MAX_ALIAS_VALUES
            if expanded_size(node, limit) > limit:
                raise YamlLimitError(f"too many YAML aliases ({loader.aliases:,}): they expand to more than "
                                     f"{limit:,} values (an alias bomb, or an alias inside its own anchor?): "
                                     "write the values out or use fewer *aliases")
        return loader.construct_document(node)
    finally:
        loader.dispose()


def load_yaml(path: Path, max_bytes: int = MAX_INPUT_BYTES) -> Any:
    """The YAML file at ``path`` (UTF-8), parsed by :func:`parse_yaml`; YamlLimitError if it is larger
    than ``max_bytes``. OSError and UnicodeDecodeError are the caller's to report."""
    size = Path(path).stat().st_size
    if size > max_bytes:
        raise YamlLimitError(f"the file is {size / 1e6:.1f} MB, more than fg_calib reads for one "
                             f"({max_bytes / 1e6:g} MB): is it the right file?")
    with open(path, encoding="utf-8") as f:
        text = f.read(max_bytes + 1)  # a file growing while read stays bounded too
    if len(text) > max_bytes:
        raise YamlLimitError(f"the file is larger than fg_calib reads for one ({max_bytes / 1e6:g} MB)")
    return parse_yaml(text)
