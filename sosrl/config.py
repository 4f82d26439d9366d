"""Typed configuration: dataclass schemas filled from YAML and dotted overrides.

A config is a tree of frozen dataclasses holding values only. :func:`from_dict` builds one from
plain data (as read from YAML), checking every field's type and rejecting unknown keys;
:func:`apply_overrides` applies ``a.b.c=value`` strings (values parsed as YAML) before that; and
:func:`to_dict` turns a config back into plain data for saving beside a run. Errors are
:class:`ConfigError` and always name the dotted field and the offending value.

Example:
    >>> from sosrl.envs.box_pushing import BoxPushingConfig
    >>> cfg = from_dict(BoxPushingConfig, {"substeps": 10}, prefix="env")
    >>> cfg.substeps
    10
"""

from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin, get_type_hints

import yaml

from sosrl.errors import ArtifactError, ConfigError

__all__ = [
    "ConfigError",
    "apply_overrides",
    "check",
    "check_device",
    "dump_yaml",
    "from_dict",
    "load_yaml",
    "parse_override",
    "read_yaml",
    "to_dict",
]

T = TypeVar("T")


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader (YAML 1.1) with YAML 1.2's floats: ``1e-3`` and ``5E4`` are numbers
    there, where YAML 1.1 reads them as strings (it wants a dot: ``1.0e-3``)."""


class _Dumper(yaml.SafeDumper):
    """PyYAML's safe dumper, quoting the strings that :class:`_Loader` would read as floats (a
    run named ``1e3``), so that what it writes reads back the same."""


def _construct_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False):
    """A mapping whose keys are all different: YAML itself lets the last of two equal keys win
    silently, which would hide a typo'd copy of a setting."""
    seen: dict[Any, Any] = {}
    for key_node, _ in node.value:  # the keys written here; merged ones (<<) may be replaced
        if key_node.tag == "tag:yaml.org,2002:merge":
            continue
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                problem=f"the key {key!r} appears twice ({seen[key]} and",
                problem_mark=key_node.start_mark,
            )
        try:
            seen[key] = f"line {key_node.start_mark.line + 1}"
        except TypeError:  # an unhashable key: the safe constructor refuses it below
            break
    return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)

_EXPONENT_FLOAT = re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9][0-9_]*)[eE][-+]?[0-9]+$")
for _cls in (_Loader, _Dumper):
    _cls.add_implicit_resolver("tag:yaml.org,2002:float", _EXPONENT_FLOAT, list("-+0123456789."))


def read_yaml(text: str) -> Any:
    """``text`` parsed as YAML by the safe loader, exponents without a dot read as floats."""
    return yaml.load(text, Loader=_Loader)  # a SafeLoader: builds plain data only


def yaml_problem(err: yaml.YAMLError) -> str:
    """One line of what PyYAML found wrong and where (its own message spans several lines and
    quotes the text)."""
    problem = getattr(err, "problem", None)
    mark = getattr(err, "problem_mark", None)
    if problem is None:
        return " ".join(str(err).split())
    where = f"line {mark.line + 1}" if mark is not None else ""
    if problem.endswith(" and"):  # the duplicate key's message ends with its second line
        return f"{problem} {where})"
    return f"{problem} at {where}, column {mark.column + 1}" if mark is not None else problem


def dump_yaml(data: Any, flow: bool = False) -> str:
    """Plain ``data`` as YAML that :func:`read_yaml` reads back equal (keys in their order;
    with ``flow``, on one line, as an override's value)."""
    text = yaml.dump(data, Dumper=_Dumper, sort_keys=False, default_flow_style=flow or None)
    return text.strip().removesuffix("...").strip() if flow else text


def check(condition: bool, field: str, value: Any, reason: str) -> None:
    """Raise :class:`ConfigError` for ``field`` unless ``condition`` holds."""
    if not condition:
        raise ConfigError(field, value, reason)


DEVICE = re.compile(r"cpu|cuda(:[0-9]+)?")
"""The torch devices sosrl runs on: ``cpu``, ``cuda`` or ``cuda:<index>``."""


def check_device(value: Any, field: str) -> None:
    """Raise :class:`ConfigError` for ``field`` unless ``value`` is a device of :data:`DEVICE`."""
    ok = isinstance(value, str) and DEVICE.fullmatch(value) is not None
    check(ok, field, value, "must be cpu, cuda or cuda:<index>")


def _join(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def _convert(tp: Any, value: Any, field: str) -> Any:
    """Check ``value`` against the annotation ``tp`` and return it in canonical form."""
    origin = get_origin(tp)
    if tp is Any:
        return value
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(field, value, f"expected a mapping for {tp.__name__}")
        return from_dict(tp, value, prefix=field)
    if origin is Literal:
        choices = get_args(tp)
        if value not in choices:
            raise ConfigError(field, value, f"must be one of {list(choices)}")
        return value
    if origin in (typing.Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(arg, value, field)
            except ConfigError as err:
                errors.append(str(err))
        raise ConfigError(field, value, f"does not match {tp}")
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(field, value, "expected true or false")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(field, value, "expected an integer")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(field, value, "expected a number")
        if not math.isfinite(value):
            raise ConfigError(field, value, "expected a finite number")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(field, value, "expected a string")
        return value
    if origin is dict:
        key_type, value_type = get_args(tp) or (str, Any)
        if not isinstance(value, Mapping):
            raise ConfigError(field, value, "expected a mapping")
        return {
            _convert(key_type, k, f"{field}[{k!r}]"): _convert(value_type, v, f"{field}.{k}")
            for k, v in value.items()
        }
    if origin is tuple:
        args = get_args(tp)
        if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
            raise ConfigError(field, value, "expected a list")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{field}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(field, value, f"expected a list of {len(args)} values")
        return tuple(
            _convert(a, v, f"{field}[{i}]")
            for i, (a, v) in enumerate(zip(args, value, strict=True))
        )
    raise TypeError(f"unsupported annotation {tp!r} for {field}")


def from_dict(cls: type[T], data: Mapping[str, Any] | None, prefix: str = "") -> T:
    """Build the dataclass ``cls`` from plain data, strictly.

    Args:
        cls: a dataclass whose fields are annotated with bool, int, float, str, ``Literal``,
            fixed or variadic tuples, optionals or nested dataclasses.
        data: mapping of field names to values; missing fields take their defaults.
        prefix: dotted path of ``cls`` within the whole config, used in error messages.

    Raises:
        ConfigError: on an unknown key, a wrong type, or a value the class's ``validate``
            rejects.
    """
    data = {} if data is None else data
    if not isinstance(data, Mapping):
        raise ConfigError(prefix or "config", data, "expected a mapping")
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for key in data:
        if key not in fields:
            raise ConfigError(
                _join(prefix, str(key)), data[key], f"unknown key; known keys: {sorted(fields)}"
            )
    for name, f in fields.items():
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        if required and name not in data:
            raise ConfigError(_join(prefix, name), None, "is required and missing")
    kwargs = {name: _convert(hints[name], data[name], _join(prefix, name)) for name in data}
    obj = cls(**kwargs)
    validate = getattr(obj, "validate", None)
    if validate is not None:
        validate(prefix)
    return obj


def to_dict(obj: Any) -> Any:
    """Turn a config (nested dataclasses, tuples, mappings) into plain YAML-able data."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        return {k: to_dict(v) for k, v in obj.items()}
    if isinstance(obj, (tuple, list)):
        return [to_dict(v) for v in obj]
    return obj


def parse_override(text: str) -> tuple[list[str], Any]:
    """Split ``"a.b=value"`` into ``(["a", "b"], value)``, the value parsed as YAML."""
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError(text, text, "an override must look like key.sub=value")
    path = key.strip().split(".")
    if any(not p for p in path):
        raise ConfigError(key, text, "empty part in dotted key")
    try:
        value = read_yaml(raw) if raw.strip() else ""
    except yaml.YAMLError as err:
        raise ConfigError(key, raw, f"value is not valid YAML: {err}") from None
    return path, value


def apply_overrides(data: Mapping[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """Return a deep copy of ``data`` with each ``key.sub=value`` override applied.

    Unknown keys are not rejected here but by :func:`from_dict`, which sees the full schema.
    """
    out = _deep_copy(data)
    for text in overrides:
        path, value = parse_override(text)
        node = out
        for i, part in enumerate(path[:-1]):
            child = node.get(part)
            if child is None:
                child = node[part] = {}
            elif not isinstance(child, dict):
                raise ConfigError(".".join(path[: i + 1]), child, "is a value, not a section")
            node = child
        node[path[-1]] = value
    return out


def _deep_copy(data: Mapping[str, Any]) -> dict[str, Any]:
    return {k: _deep_copy(v) if isinstance(v, Mapping) else v for k, v in data.items()}


def load_yaml(path: str | Path, empty_ok: bool = True) -> dict[str, Any]:
    """Read a YAML mapping from ``path`` (an empty file gives ``{}``, or is refused unless
    ``empty_ok``).

    Raises:
        ArtifactError: naming the file, when it cannot be read, is not text, is not YAML (a
            key given twice included), or holds something other than a mapping.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ArtifactError(path, f"cannot read it: {err.strerror}") from None
    except UnicodeDecodeError:
        raise ArtifactError(path, "not a YAML file: its bytes are not text") from None
    try:
        data = read_yaml(text)
    except yaml.YAMLError as err:
        raise ArtifactError(path, f"not valid YAML: {yaml_problem(err)}") from None
    if data is None and empty_ok:
        return {}
    if not isinstance(data, dict):
        found = "nothing" if data is None else f"a {type(data).__name__}"
        raise ArtifactError(path, f"must hold a mapping (key: value lines) and holds {found}")
    return data
