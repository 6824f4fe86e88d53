"""fg_calib's errors: one base, one kind for input the user can fix, and each layer's class under it.

``FgCalibError`` is the base. ``InputError`` is bad input: the CLI prints its message as one
``error:`` line and exits 2 (any other exception is a bug of ours). Besides its message an
InputError says *where* the problem is, as plain attributes that are None when unknown:

* ``file``: the input file (config, scenario, bag, URDF, result folder) the message is about;
* ``key``: the key path in that file (``parameters[2].free[1]``, ``cameras[0].frame``);
* ``topic``, ``frame``, ``joint``: the bag topic, robot frame or joint concerned;
* ``detail``: the message without the location its raiser put in front (``FILE: `` of
  :meth:`InputError.in_file`, ``KEY: `` of a :class:`SchemaError`), for callers that name the place
  themselves (a temporary file, one alternative of several); else the whole message.

``str(err)`` is exactly the message the raising code built; the fields never change it.

Each layer keeps its own class (``ConfigError``, ``RobotError``, ...), importable from its layer's
module as before; they are defined here so that this module is the one list of them.
``SchemaError`` is the YAML loader's (:mod:`fg_calib.schema`): a message relative to a file, which
the loader's caller turns into its own layer's error with the file in front
(:meth:`InputError.in_file`). ``PriorError`` is not an input error: it is raised on matrices the
code computed, and whoever hands a user's covariance to it re-raises it as their own input error.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Self

_WHERE = ("file", "key", "topic", "frame", "joint")


class FgCalibError(Exception):
    """Any error fg_calib raises on purpose."""


class InputError(FgCalibError):
    """Bad input the user can fix; the message names the problem and the fix (see the module doc)."""

    def __init__(self, message: str, *, file: str | Path | None = None, key: str | None = None,
                 topic: str | None = None, frame: str | None = None, joint: str | None = None,
                 detail: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.file = None if file is None else str(file)
        self.key = key
        self.topic = topic
        self.frame = frame
        self.joint = joint
        self.detail = message if detail is None else detail

    @property
    def where(self) -> dict[str, str]:
        """The location fields that are known (file, key, topic, frame, joint)."""
        return {k: v for k in _WHERE if (v := getattr(self, k)) is not None}

    @classmethod
    def in_file(cls, file: str | Path | None, detail: str | InputError, *, name: str | None = None) -> Self:
        """The error ``NAME: DETAIL`` about ``file`` (NAME defaults to the file's path).

        ``detail`` may be an error raised relative to the file (a :class:`SchemaError`): its key,
        topic, frame and joint are kept, and ``file`` becomes this file, the one its key is in.
        """
        fields: dict[str, Any] = {**(detail.where if isinstance(detail, InputError) else {}), "file": file}
        return cls(f"{file if name is None else name}: {detail}", detail=str(detail), **fields)

    def __reduce__(self) -> tuple[Any, ...]:
        # keep the fields across pickling (Exception's default rebuilds from the message alone)
        return _rebuild, (type(self), self.message, self.where, self.detail)


def _rebuild(cls: type[InputError], message: str, where: dict[str, str], detail: str) -> InputError:
    return cls(message, detail=detail, **where)


class SchemaError(InputError):
    """A value at a key path of a YAML file that does not fit its schema, relative to that file:
    ``KEY: REASON``; the loader's caller puts the file in front (``InputError.in_file``)."""

    def __init__(self, key: str, reason: str, *, topic: str | None = None, frame: str | None = None,
                 joint: str | None = None) -> None:
        super().__init__(f"{key}: {reason}", key=key, topic=topic, frame=frame, joint=joint, detail=reason)

    @classmethod
    def within(cls, key: str, err: InputError) -> SchemaError:
        """``KEY: ERR`` for another layer's error met at key path ``key`` (its topic, frame and joint kept)."""
        return cls(key, str(err), topic=err.topic, frame=err.frame, joint=err.joint)

    def __reduce__(self) -> tuple[Any, ...]:
        return _rebuild_schema, (self.where, self.detail)


def _rebuild_schema(where: dict[str, str], reason: str) -> SchemaError:
    return SchemaError(where["key"], reason, topic=where.get("topic"), frame=where.get("frame"),
                       joint=where.get("joint"))


# -- each layer's input errors, in stage order -------------------------------------------------

class ConfigError(InputError):
    """The config file is missing, malformed or names something that does not exist."""


class RobotError(InputError):
    """A URDF that cannot be loaded, or a frame/joint the robot does not have."""


class BagError(InputError):
    """A bag cannot be read or written; the message names the file/topic and the fix."""


class DataError(InputError):
    """The recorded data cannot be used as configured (unknown frames, no joint states, ...)."""


class ParameterError(InputError):
    """A configured parameter that does not fit the robot (unknown joint, angle on a fixed joint)."""


class SolveError(InputError):
    """The solver cannot proceed (e.g. a rank-deficient system for Gauss–Newton/Dogleg)."""


class OutputError(InputError):
    """The output folder cannot be written (or would overwrite an input)."""


class InspectError(InputError):
    """``fgcalib inspect --strict`` found a problem (the message names the first one)."""


class RecalibrationError(InputError):
    """An earlier result that does not fit the config, or recalibrate options that do not fit together."""


class SimError(InputError):
    """A scenario that cannot be simulated; the message names the file, the key and the fix."""


class ExperimentError(InputError):
    """An experiment that cannot run on the given input (wrong file kind, bad option)."""


class SweepError(InputError):
    """A sweep engine that cannot be used as asked (--workers, an unreachable --scheduler)."""


class FleetError(InputError):
    """``fgcalib fleet`` inputs that do not fit together (names, output folders) or a robot that failed."""


class PlanError(InputError):
    """A pose plan that cannot be made: bad candidates, too few feasible poses, a bad option."""


# -- internal ----------------------------------------------------------------------------------

class PriorError(FgCalibError):
    """A prior covariance that is not symmetric positive definite, or does not fit the parameters."""
