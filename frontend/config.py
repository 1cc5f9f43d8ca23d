"""Typed configuration: frozen dataclasses with defaults in code, overridden by YAML.

YAML files follow the ROS 2 parameter-file layout::

    twinslam:              # node name
      ros__parameters:
        ekf:
          association: mahalanobis

:func:`build` turns a mapping into a (nested) dataclass, checking every field's type and naming
``file: section.field`` in any error; :func:`to_dict` is its inverse, so the effective config can
be saved next to every result and read back to reproduce a run.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

from twinslam.frontend.errors import ConfigError
from twinslam.frontend.se2 import Pose2

T = TypeVar("T")

ROS_PARAMETERS = "ros__parameters"


def load_yaml(path: Path | str) -> Any:
    """Parse a YAML file; a missing file or a syntax error is one :class:`ConfigError`."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read ({exc.strerror or exc})") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{p}: not a UTF-8 text file (byte {exc.start}: {exc.reason})"
        ) from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = " ".join(str(getattr(exc, "problem", None) or exc).split())  # one line
        raise ConfigError(f"{p}: malformed YAML{where}: {problem}") from exc


def load_parameters(path: Path | str, node: str | None = None) -> dict[str, Any]:
    """The ``ros__parameters`` mapping of ``node`` (or of the only node) in a ROS 2 YAML file."""
    data = load_yaml(path)
    if not isinstance(data, dict) or not data:
        raise ConfigError(f"{path}: expected a mapping 'NODE: {{ros__parameters: ...}}'")
    if node is None:
        if len(data) != 1:
            raise ConfigError(f"{path}: several nodes ({', '.join(map(str, data))}); name one")
        node = next(iter(data))
    if node not in data:
        raise ConfigError(f"{path}: no node '{node}' (found {', '.join(map(str, data))})")
    section = data[node]
    if not isinstance(section, dict) or ROS_PARAMETERS not in section:
        raise ConfigError(f"{path}: node '{node}' has no '{ROS_PARAMETERS}' mapping")
    params = section[ROS_PARAMETERS]
    if not isinstance(params, dict):
        raise ConfigError(f"{path}: '{node}.{ROS_PARAMETERS}' must be a mapping")
    return params


def dump_parameters(node: str, params: Mapping[str, Any]) -> str:
    """YAML text in the ROS 2 parameter layout."""
    return yaml.safe_dump({node: {ROS_PARAMETERS: dict(params)}}, sort_keys=False)


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def _convert(value: Any, tp: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    if origin is typing.Union or origin is types.UnionType:
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(value, arg, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if len(errors) == 1 else f"{where}: {value!r} fits no type")
    if origin is typing.Literal:
        allowed = typing.get_args(tp)
        if value not in allowed:
            raise ConfigError(f"{where}: {value!r} is not one of {', '.join(map(repr, allowed))}")
        return value
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        args = typing.get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(args) != len(value):
                raise ConfigError(f"{where}: expected {len(args)} items, got {len(value)}")
            pairs = enumerate(zip(args, value, strict=True))
            items = [_convert(v, a, f"{where}[{i}]") for i, (a, v) in pairs]
        else:
            item_tp = args[0] if args else Any
            items = [_convert(v, item_tp, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if tp is Any:
        return value
    if tp is Pose2:
        if isinstance(value, Pose2):
            return value
        if not (isinstance(value, (list, tuple)) and len(value) == 3):
            raise ConfigError(f"{where}: expected a pose [x, y, theta], got {value!r}")
        x, y, th = (_convert(v, float, f"{where}[{i}]") for i, v in enumerate(value))
        return Pose2(x, y, th)
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a mapping of {_type_name(tp)} fields")
        return build(tp, value, where)
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        try:
            return tp(value)
        except ValueError:
            choices = ", ".join(repr(m.value) for m in tp)
            raise ConfigError(f"{where}: {value!r} is not one of {choices}") from None
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, str):
            # YAML 1.1 reads an exponent without a dot (``1e-2``) as a string
            try:
                value = float(value)
            except ValueError:
                raise ConfigError(f"{where}: expected a number, got {value!r}") from None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        f = float(value)
        if math.isnan(f):
            raise ConfigError(f"{where}: NaN is not a valid value")
        return f
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    raise ConfigError(f"{where}: unsupported field type {_type_name(tp)}")


def build(cls: type[T], values: Mapping[str, Any] | None, where: str = "") -> T:
    """Build dataclass ``cls`` from ``values``; missing fields keep their defaults.

    Unknown keys and wrong types raise :class:`ConfigError` naming ``where.field``; a
    ``__post_init__`` check that raises :class:`ConfigError` gets ``where`` prepended.
    """
    if not (dataclasses.is_dataclass(cls) and isinstance(cls, type)):
        raise TypeError(f"{cls!r} is not a dataclass")
    values = values or {}
    if not isinstance(values, Mapping):
        raise ConfigError(f"{where or _type_name(cls)}: expected a mapping, got {values!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        prefix = f"{where}." if where else ""
        raise ConfigError(
            f"unknown parameter {prefix}{unknown[0]} (expected one of {', '.join(sorted(fields))})"
        )
    kwargs = {
        name: _convert(v, hints[name], f"{where}.{name}" if where else name)
        for name, v in values.items()
    }
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        if where:
            raise ConfigError(f"{where}: {exc}") from exc
        raise


def to_dict(obj: Any) -> Any:
    """A plain YAML-safe structure for a (nested) dataclass; inverse of :func:`build`."""
    if isinstance(obj, Pose2):
        return [obj.x, obj.y, obj.theta]
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, enum.Enum):
        return obj.value
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, Mapping):
        return {str(k): to_dict(v) for k, v in obj.items()}
    if hasattr(obj, "item") and callable(obj.item):  # numpy scalar
        return obj.item()
    return obj



def merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``over`` laid on top: mappings merge key by key, anything else in ``over``
    (a value, a list, ``None``) replaces what ``base`` has.  Neither argument is changed."""
    out: dict[str, Any] = dict(base)
    for key, value in over.items():
        below = out.get(key)
        if isinstance(value, Mapping) and isinstance(below, Mapping):
            out[key] = merge(below, value)
        else:
            out[key] = value
    return out
