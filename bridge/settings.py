"""Settings declared once: typed fields from which TOML tables, CLI flags and jobs derive.

A group of settings is a :class:`Settings` (a frozen pydantic model that refuses unknown
keys); each field is declared with :func:`setting`: its type (closed sets of names are
enums, :class:`enum.StrEnum`), default, unit and help text. From that one declaration

* the experiment TOML's tables validate (``bridge.pipeline.config``; :func:`error_line`
  turns pydantic's errors into one line naming the full key);
* the command-line flags are built (:func:`add_flags`: ``--kebab-name``, the type, the
  choices of an enum, the default and the help with its unit);
* the job objects inherit them (``bridge.sim.jobs.SimulationJob``), and the TOML
  reference in ``docs/`` is generated (:func:`describe`).

This module imports nothing of the project, so that every layer may use it.
"""

from __future__ import annotations

import argparse
import enum
import math
import tomllib
import types
import typing
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, ClassVar, Self

from pydantic import BaseModel, ConfigDict, Field, ValidationError

__all__ = [
    "FieldInfoRow",
    "Settings",
    "add_flags",
    "describe",
    "error_line",
    "StandaloneSettings",
    "setting",
]


def setting(default: Any, help: str, *, unit: str | None = None, **constraints: Any) -> Any:
    """One setting: its default, help text and unit; ``constraints`` are pydantic's (``gt``...).

    Args:
        default: the default value (a tuple for lists).
        help: what it means, in one or a few sentences (the TOML reference and ``--help``).
        unit: its unit, e.g. ``"s"`` or ``"m/s"`` (``None``: none).
        **constraints: :func:`pydantic.Field` bounds (``gt``, ``ge``, ``lt``, ``le``,
            ``min_length``).
    """
    extra: dict[str, Any] | None = {"unit": unit} if unit else None
    return Field(default, description=help, json_schema_extra=extra, **constraints)


class Settings(BaseModel):
    """A frozen group of settings; unknown keys are refused (see the module doc).

    A bad value raises :class:`ValueError` with one line naming the full key
    (``SECTION.key``, :func:`error_line`).
    """

    model_config = ConfigDict(frozen=True, extra="forbid", use_enum_values=False,
                              validate_default=True)  # fmt: skip
    SECTION: ClassVar[str] = ""
    """The key of this group in messages, e.g. ``experiment.learner`` (``""``: none)."""

    def __init__(self, **data: Any) -> None:
        try:
            super().__init__(**data)
        except ValidationError as exc:
            raise ValueError(error_line(exc, self.SECTION, type(self))) from None

    def replace(self, **changes: Any) -> Any:
        """A copy with ``changes`` applied and validated (``dataclasses.replace``'s role)."""
        data = {name: getattr(self, name) for name in type(self).model_fields}
        data.update(changes)
        return type(self)(**data)

    def to_dict(self) -> dict[str, Any]:
        """Plain TOML-like dictionary.

        Tuples become lists, enums their values, nested settings their dictionaries.
        """
        return {name: _plain(getattr(self, name)) for name in type(self).model_fields}


def _plain(value: Any) -> Any:
    if isinstance(value, Settings):
        return value.to_dict()
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    return value


# ----------------------------------------------------------------------------- errors
_MESSAGES = {
    "int_type": "expected an integer", "int_parsing": "expected an integer",
    "int_from_float": "expected an integer", "float_type": "expected a number",
    "float_parsing": "expected a number", "finite_number": "expected a finite number",
    "bool_type": "expected true or false", "bool_parsing": "expected true or false",
    "string_type": "expected a string", "tuple_type": "expected a list",
    "list_type": "expected a list", "dict_type": "expected a table",
    "model_type": "expected a table", "model_attributes_type": "expected a table",
}  # fmt: skip


def _class_at(cls: type[Settings] | None, loc: tuple[Any, ...]) -> type[Settings] | None:
    """The settings class that holds the last key of ``loc`` (for its list of known keys)."""
    for part in loc[:-1]:
        if cls is None or not isinstance(part, str) or part not in cls.model_fields:
            return None
        nxt = cls.model_fields[part].annotation
        cls = nxt if isinstance(nxt, type) and issubclass(nxt, Settings) else None
    return cls


def _message(err: Mapping[str, Any], cls: type[Settings] | None) -> str:
    """One of pydantic's errors in the project's words (``expected ..., got ...``)."""
    kind, ctx = str(err["type"]), err.get("ctx") or {}
    got = err.get("input")
    shown = repr(got) if isinstance(got, str) else str(got)
    if kind == "extra_forbidden":
        holder = _class_at(cls, tuple(err["loc"]))
        known = ", ".join(sorted(holder.model_fields)) if holder is not None else ""
        return f"unknown key (known: {known})" if known else "unknown key"
    if kind in ("enum", "literal_error"):
        names = str(ctx.get("expected", "")).replace(" or ", ", ").replace("'", "")
        return f"expected one of {names}, got {shown}"
    if kind in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        op = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<",
              "less_than_equal": "<="}[kind]  # fmt: skip
        bound = next(iter(ctx.values()))
        return f"expected a value {op} {bound}, got {shown}"
    if kind == "too_short":
        return f"expected a non-empty list, got {shown}"
    if kind in ("value_error", "assertion_error"):
        text = str(ctx.get("error", err["msg"]))
        last = str(err["loc"][-1]) if err["loc"] else ""
        return text[len(last) + 2:] if last and text.startswith(f"{last}: ") else text
    return f"{_MESSAGES.get(kind, err['msg'])}, got {shown}"


def error_line(exc: ValidationError, prefix: str, cls: type[Settings] | None = None) -> str:
    """The first error of ``exc`` as ``prefix.key[index]: message``.

    Args:
        exc: pydantic's error.
        prefix: the table's key, e.g. ``"experiment.learner"``.
        cls: the settings class (its known keys are listed for an unknown one).
    """
    err = exc.errors()[0]
    key = prefix
    for part in err["loc"]:
        if isinstance(part, int):
            key += f"[{part}]"
        elif not str(part).startswith(("function-", "tagged-union", "json-or-python")):
            key += f".{part}" if key else str(part)
    message = _message(err, cls)
    head, sep, rest = message.partition(": ")
    if sep and err["type"] == "value_error" and head.replace(".", "").replace("_", "").replace(
        "[", "").replace("]", "").isalnum():  # a check names its field: join the key
        if prefix and head.startswith(prefix + "."):
            key = head  # a nested group's own message, already under its full key
        else:
            key = f"{key}.{head}" if key else head
        message = rest
    return f"{key}: {message}" if key else message


# ----------------------------------------------------------------------------- CLI flags
def _enum_of(annotation: Any) -> type[enum.Enum] | None:
    for arg in (annotation, *typing.get_args(annotation)):
        if isinstance(arg, type) and issubclass(arg, enum.Enum):
            return arg
    return None


def _scalar_of(annotation: Any) -> type:
    """The argparse type of a field: its scalar type, an optional's inner type."""
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        inner = [a for a in typing.get_args(annotation) if a is not type(None)]
        return _scalar_of(inner[0]) if len(inner) == 1 else str
    if typing.get_origin(annotation) is typing.Annotated:
        return _scalar_of(typing.get_args(annotation)[0])
    return annotation if annotation in (int, float, str, bool) else str


def flag_help(cls: type[Settings], name: str) -> str:
    """The ``--help`` text of a field: its help, unit and default."""
    info = cls.model_fields[name]
    unit = (info.json_schema_extra or {}).get("unit") if isinstance(
        info.json_schema_extra, dict) else None  # fmt: skip
    default = _plain(info.default)
    text = (info.description or "").replace("%", "%%")
    return f"{text} [{unit}] (default {default})" if unit else f"{text} (default {default})"


def add_flags(
    parser: argparse.ArgumentParser, cls: type[Settings], names: Iterable[str]
) -> None:
    """Add one ``--kebab-name`` flag per field of ``cls`` named in ``names``.

    The flag's type, choices (an enum's values) and default come from the field, the help
    from its description and unit. Parsed values are the enum's values (strings); a job
    built from them validates them again.
    """
    for name in names:
        info = cls.model_fields[name]
        kind = _enum_of(info.annotation)
        flag = "--" + name.replace("_", "-")
        default = _plain(info.default)
        if kind is not None:
            parser.add_argument(flag, choices=[m.value for m in kind], default=default,
                                help=flag_help(cls, name))  # fmt: skip
            continue
        scalar = _scalar_of(info.annotation)
        if scalar is bool:
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=default,
                                help=flag_help(cls, name))  # fmt: skip
            continue
        parser.add_argument(flag, type=scalar, default=default, help=flag_help(cls, name))


# ----------------------------------------------------------------------------- reference
class FieldInfoRow(typing.NamedTuple):
    """One setting as the TOML reference shows it."""

    name: str
    type: str
    default: Any
    allowed: str
    unit: str
    help: str


def _type_name(annotation: Any) -> str:
    """A field's type in a reader's words: ``number``, ``list of integer``, ``choice``..."""
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is typing.Annotated:
        return _type_name(args[0])
    if origin in (typing.Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        text = " or ".join(_type_name(a) for a in inner)
        return f"{text} (optional)" if len(inner) < len(args) else text
    if origin is tuple:
        return f"list of {_type_name(args[0])}" if args else "list"
    if isinstance(annotation, type) and issubclass(annotation, enum.Enum):
        return "choice"
    names = {int: "integer", float: "number", str: "string", bool: "true or false"}
    if annotation in names:
        return names[annotation]
    return "any (see meaning)" if annotation is Any else getattr(annotation, "__name__", "value")


def describe(cls: type[Settings]) -> list[FieldInfoRow]:
    """Every field of ``cls``: name, type, default, allowed values, unit and help."""
    rows = []
    for name, info in cls.model_fields.items():
        kind = _enum_of(info.annotation)
        allowed = ", ".join(m.value for m in kind) if kind is not None else _bounds(info)
        extra = info.json_schema_extra if isinstance(info.json_schema_extra, dict) else {}
        default = _plain(info.get_default(call_default_factory=True))
        rows.append(FieldInfoRow(name, _type_name(info.annotation), default, allowed,
                                 str(extra.get("unit") or ""), info.description or ""))
    return rows


def _bounds(info: Any) -> str:
    parts = []
    for meta in info.metadata:
        for attr, op in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
            v = getattr(meta, attr, None)
            if v is not None and not (isinstance(v, float) and math.isinf(v)):
                parts.append(f"{op} {v}")
    return ", ".join(parts)



class StandaloneSettings(Settings):
    """The one table ``[experiment.<TABLE>]`` of a file that holds only it (module doc).

    Such a file (a live experiment, a grid-refinement study) has ``[experiment] name`` and
    ``output`` (fields of the subclass) and that one sub-table.
    """

    TABLE: ClassVar[str] = ""
    """The sub-table's key, e.g. ``live``."""

    @classmethod
    def from_toml(cls, data: Mapping[str, Any], source: str) -> Self:
        """Parse a parsed TOML document.

        Raises:
            ValueError: unknown or bad keys (one line naming ``source`` and the key).
        """
        key = cls.TABLE
        exp = dict(data.get("experiment", {}))
        table = dict(exp.pop(key, {}))
        extra = sorted(set(exp) - {"name", "output"})
        if extra:
            raise ValueError(f"{source}: experiment: unknown key {extra[0]!r} in a file with "
                             f"[experiment.{key}]")  # fmt: skip
        unknown = sorted(set(table) - set(cls.model_fields) - {"name", "output"})
        if unknown:
            raise ValueError(f"{source}: experiment.{key}: unknown key {unknown[0]!r}")
        kw: dict[str, Any] = {k: exp[k] for k in ("name", "output") if k in exp}
        try:
            return cls(**kw, **table)
        except ValueError as exc:
            raise ValueError(f"{source}: {exc}") from None

    @classmethod
    def read(cls, path: str | Path) -> Self:
        """:meth:`from_toml` of the TOML file ``path``.

        Raises:
            ValueError: TOML syntax errors (file and position), unknown or bad keys.
            OSError: the file cannot be read.
        """
        try:
            data = tomllib.loads(Path(path).read_text())
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{path}: {exc}") from None
        return cls.from_toml(data, str(path))

    @classmethod
    def in_file(cls, path: str | Path) -> bool:
        """Whether the TOML file ``path`` has this table; False if unreadable."""
        try:
            data = tomllib.loads(Path(path).read_text())
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
            return False
        exp = data.get("experiment")
        return isinstance(exp, dict) and cls.TABLE in exp
