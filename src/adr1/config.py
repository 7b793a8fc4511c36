"""One mechanism for every settings dataclass: JSON form, checked loading, help text and command-line flags.

A config is a (frozen) dataclass whose ``__post_init__`` validates its values, so no instance
with a bad value exists. Each field is documented by the string literal under it (an attribute
docstring); that text is the field's ``--help``. The functions here are driven by the fields
alone and work on any dataclass:

- :func:`to_dict`: the JSON-ready form (tuples and sets as lists, enums as their values,
  nested dataclasses as objects);
- :func:`from_dict`: its inverse, refusing unknown keys and missing required keys by name
  and checking every value against the field's annotation;
- :func:`add_config_flags` / :func:`config_from_args`: one ``--field-name`` flag per field,
  and the config built back from the parsed arguments.

:class:`Config` is a mixin giving a dataclass these as ``to_dict`` / ``from_dict`` methods.
A class may map keys of its older saved form to their current field names in
``RENAMED_KEYS``; :func:`from_dict` reads the old key as the new one, and skips the keys named
in ``LEGACY_KEYS`` (fields that moved elsewhere, e.g. training settings that left a model config).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import enum
import functools
import inspect
import math
import re
import sys
import textwrap
import types
import typing
from collections.abc import Iterable, Mapping
from itertools import pairwise
from pathlib import Path
from typing import Any, ClassVar, Literal, TypeVar, Union

import numpy as np

from adr1.errors import Adr1Error, did_you_mean
from adr1.io.json_file import parse_json, read_json_bytes

_T = TypeVar("_T")

CHOICES = "choices"
"""Key of a field's ``metadata`` holding the values a ``str`` field (or each item of a tuple field) may take."""


class ConfigError(Adr1Error, ValueError):
    """A settings object or file that does not fit its dataclass; the message names where and the field."""


class Config:
    """Mixin: :func:`to_dict` and :func:`from_dict` as methods of a config dataclass."""

    RENAMED_KEYS: ClassVar[dict[str, str]] = {}
    """Old saved key -> current field name; :func:`from_dict` reads the old key as the new one."""
    LEGACY_KEYS: ClassVar[frozenset[str]] = frozenset()
    """Keys of an older saved form that are no fields any more (they moved to another config); :func:`from_dict` skips them."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (see :func:`to_dict`); :meth:`from_dict` inverts it."""
        return to_dict(self)

    @classmethod
    def from_dict(cls: type[_T], data: Any, where: str | None = None, *, base: Any = None) -> _T:
        """Build from :meth:`to_dict` output (see :func:`from_dict`); raises :class:`ConfigError` naming ``where``."""
        return from_dict(cls, data, where, base=base)


def choices(values: Iterable[Any]) -> dict[str, tuple[Any, ...]]:
    """Field metadata restricting a field to ``values``: ``field(default=..., metadata=choices(MODES))``."""
    return {CHOICES: tuple(values)}


# -- JSON form -------------------------------------------------------------------------------------------------


def to_dict(obj: Any) -> dict[str, Any]:
    """The JSON-ready form of the dataclass instance ``obj``: one key per ``init`` field, in field order."""
    if not dataclasses.is_dataclass(obj) or isinstance(obj, type):
        raise TypeError(f"to_dict expects a dataclass instance, got {type(obj).__name__}")
    return {f.name: _to_json(getattr(obj, f.name), f"{type(obj).__name__}.{f.name}") for f in dataclasses.fields(obj) if f.init}


def _to_json(value: Any, where: str) -> Any:
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return to_dict(value)
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, (frozenset, set)):
        return sorted(_to_json(v, where) for v in value)
    if isinstance(value, (tuple, list)):
        return [_to_json(v, where) for v in value]
    if isinstance(value, Mapping):
        return {str(k): _to_json(v, where) for k, v in value.items()}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"{where}: a {type(value).__name__} has no JSON form")


def from_dict(cls: type[_T], data: Any, where: str | None = None, *, base: _T | None = None) -> _T:
    """Build the dataclass ``cls`` from :func:`to_dict` output ``data`` (a JSON object).

    Keys not among ``cls``'s fields are refused by name (after reading ``cls.RENAMED_KEYS`` and
    skipping ``cls.LEGACY_KEYS``);
    a missing key takes the field's value in ``base`` if given, else its default, and a missing
    key without a default is refused by name. Each value must fit the field's annotation
    (JSON lists become tuples or frozensets where the field says so, objects become nested
    dataclasses). ``cls``'s own validation then runs. Every failure is a :class:`ConfigError`
    whose message starts with ``where`` (default: the class name).
    """
    where = where or cls.__name__
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: expected a JSON object of {cls.__name__}'s fields, got {type(data).__name__}")
    values = dict(data)
    for old, new in getattr(cls, "RENAMED_KEYS", {}).items():
        if old in values:
            if new in values:
                raise ConfigError(f"{where}: holds both {old!r} and its new name {new!r}")
            values[new] = values.pop(old)
    for old in getattr(cls, "LEGACY_KEYS", frozenset()):
        values.pop(old, None)
    known = [f for f in dataclasses.fields(cls) if f.init]  # type: ignore[arg-type]
    names = {f.name for f in known}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ConfigError(
            f"{where}: unknown key{'s' * (len(unknown) > 1)} {', '.join(map(repr, unknown))}; {cls.__name__} has {', '.join(sorted(names))}"
        )
    if base is None:
        missing = [
            f.name for f in known if f.name not in values and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        ]
        if missing:
            raise ConfigError(f"{where}: missing key{'s' * (len(missing) > 1)} {', '.join(map(repr, missing))}")
    hints = _type_hints(cls)  # type: ignore[arg-type]
    converted = {
        name: _from_json(hints[name], value, f"{where}: field {name!r}", _field_choices(cls, name)) for name, value in values.items()
    }
    try:
        return dataclasses.replace(base, **converted) if base is not None else cls(**converted)  # type: ignore[type-var]
    except (TypeError, ValueError) as err:
        raise ConfigError(f"{where}: {err}") from None


@functools.cache
def _type_hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _field_choices(cls: type, name: str) -> tuple[Any, ...] | None:
    field = next(f for f in dataclasses.fields(cls) if f.name == name)
    return field.metadata.get(CHOICES)


def _type_name(tp: Any) -> str:
    return tp.__name__ if isinstance(tp, type) and not typing.get_args(tp) else str(tp).replace("typing.", "")


def _from_json(tp: Any, value: Any, where: str, allowed: tuple[Any, ...] | None = None) -> Any:
    """``value`` (from JSON) as the annotation ``tp`` says; :class:`ConfigError` naming ``where`` if it does not fit."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for option in (a for a in args if a is not type(None)):
            try:
                return _from_json(option, value, where, allowed)
            except ConfigError as err:
                errors.append(str(err))
        raise ConfigError(errors[0] if len(errors) == 1 else f"{where}: expected {_type_name(tp)}, got {value!r}")
    if origin is Literal:
        if value not in args:
            raise ConfigError(f"{where}: must be one of {', '.join(map(repr, args))}, got {value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list ({_type_name(tp)}), got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_from_json(args[0], v, f"{where}[{i}]", allowed) for i, v in enumerate(value))
        if args and len(value) != len(args):
            raise ConfigError(f"{where}: expected {len(args)} items ({_type_name(tp)}), got {len(value)}")
        return tuple(_from_json(a, v, f"{where}[{i}]", allowed) for i, (a, v) in enumerate(zip(args, value))) if args else tuple(value)
    if origin in (frozenset, set):
        if not isinstance(value, (list, tuple, set, frozenset)):
            raise ConfigError(f"{where}: expected a list ({_type_name(tp)}), got {value!r}")
        item = args[0] if args else Any
        return origin(_from_json(item, v, f"{where}[{i}]", allowed) for i, v in enumerate(value))
    if origin is list:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list ({_type_name(tp)}), got {value!r}")
        return [_from_json(args[0] if args else Any, v, f"{where}[{i}]", allowed) for i, v in enumerate(value)]
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a JSON object, got {value!r}")
        return {k: _from_json(args[1] if args else Any, v, f"{where}[{k!r}]") for k, v in value.items()}
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return value if isinstance(value, tp) else from_dict(tp, value, where)
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        try:
            return value if isinstance(value, tp) else tp(value)
        except ValueError:
            raise ConfigError(f"{where}: must be one of {', '.join(repr(m.value) for m in tp)}, got {value!r}") from None
    if tp is bool:
        if not isinstance(value, (bool, np.bool_)):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return bool(value)
    if tp is int:
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return _allowed(int(value), allowed, where)
    if tp is float:
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return _allowed(value, allowed, where)
    if tp is Path:
        if not isinstance(value, (str, Path)):
            raise ConfigError(f"{where}: expected a path string, got {value!r}")
        return Path(value)
    if isinstance(tp, type) and not isinstance(value, tp):
        raise ConfigError(f"{where}: expected {_type_name(tp)}, got {value!r}")
    return value


def _allowed(value: Any, allowed: tuple[Any, ...] | None, where: str) -> Any:
    if allowed is not None and value not in allowed:
        raise ConfigError(f"{where}: must be one of {', '.join(map(repr, allowed))}, got {value!r}")
    return value


def read_config(cls: type[_T], path: str | Path, *, base: _T | None = None) -> _T:
    """:func:`from_dict` of the JSON file ``path``; a file that is not JSON is a :class:`ConfigError` naming it."""
    path = Path(path)
    data = parse_json(read_json_bytes(path, ConfigError), str(path), ConfigError)
    return from_dict(cls, data, str(path), base=base)


def require_positive(config: Any, *names: str) -> None:
    """Raise :class:`ConfigError` unless every named field of ``config`` is a finite number > 0."""
    _require(config, names, lambda v: v > 0, "a finite number > 0")


def require_non_negative(config: Any, *names: str) -> None:
    """Raise :class:`ConfigError` unless every named field of ``config`` is a finite number >= 0."""
    _require(config, names, lambda v: v >= 0, "a finite number >= 0")


def require_at_most(config: Any, limit: int, *names: str) -> None:
    """Raise :class:`ConfigError` unless every named field of ``config`` is a number <= ``limit`` (a bound on a size
    that is allocated without weights to show for it, so that a file cannot ask for an absurd one)."""
    _require(config, names, lambda v: v <= limit, f"at most {limit:,}")


def _require(config: Any, names: tuple[str, ...], test: Any, wanted: str) -> None:
    for name in names:
        value = getattr(config, name)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or not test(value):
            raise ConfigError(f"{type(config).__name__}.{name} must be {wanted}, got {value!r}")


# -- help text -------------------------------------------------------------------------------------------------


@functools.cache
def field_docs(cls: type) -> dict[str, str]:
    """Field name -> its attribute docstring (the string literal right under the field), over ``cls`` and its bases.

    A subclass's docstring for a field wins over its base's; fields without one are absent.
    """
    docs: dict[str, str] = {}
    names = {f.name for f in dataclasses.fields(cls)}
    for klass in reversed(cls.__mro__):
        if klass is object or not dataclasses.is_dataclass(klass):
            continue
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError, SyntaxError):
            continue
        body = next(node for node in ast.walk(tree) if isinstance(node, ast.ClassDef)).body
        for node, after in pairwise(body):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and node.target.id in names
                and isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant)
                and isinstance(after.value.value, str)
            ):
                docs[node.target.id] = " ".join(inspect.cleandoc(after.value.value).split())
    return docs


# -- command-line flags ----------------------------------------------------------------------------------------


_SPHINX_ROLE = re.compile(r":[a-z]+(?::[a-z]+)?:`(~[\w.]*\.)?([^`]+)`")
_DOUBLE_BACKTICKS = re.compile(r"``([^`]+)``")


def plain_text(text: str) -> str:
    """``text`` (a docstring) without Sphinx markup: a role's target alone (``~adr1.x.f`` as ``f``), double backticks dropped."""
    text = _SPHINX_ROLE.sub(r"\2", text)
    return _DOUBLE_BACKTICKS.sub(r"\1", text)


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Every flag's help ends with its default (unless the flag is required, off by default, or defaults to nothing).

    Descriptions and help texts are shown without Sphinx markup (:func:`plain_text`), so a module
    docstring can serve as a command's description.
    """

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.required or action.default is None or action.default is False or "(default" in (action.help or ""):
            return action.help
        if isinstance(action.default, (list, tuple)):
            return f"{action.help} (default: {_show(action.default).replace('%', '%%')})" if action.help else action.help
        return super()._get_help_string(action)

    def _format_text(self, text: str) -> str:
        return super()._format_text(plain_text(text))

    def _expand_help(self, action: argparse.Action) -> str:
        return plain_text(super()._expand_help(action))


class RawHelpFormatter(HelpFormatter, argparse.RawDescriptionHelpFormatter):
    """:class:`HelpFormatter` that keeps the description's own line breaks."""


class ArgumentParser(argparse.ArgumentParser):
    """The parser of every ``adr1`` command: no abbreviated flags, defaults shown in ``--help``, one-line errors.

    A usage error is one line on stderr, ``PROG: error: MESSAGE (see PROG --help)``, exit status 2;
    an unknown flag, or a value outside a flag's choices (a sub-command too), names the closest known
    ones ("did you mean").
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("allow_abbrev", False)
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def parse_known_args(self, args: Any = None, namespace: Any = None) -> Any:
        """argparse's, but a ``--flag`` this (leaf) parser does not have is refused first, with the closest flags."""
        if self._subparsers is None:
            for token in sys.argv[1:] if args is None else args:
                if token == "--":
                    break
                flag = token.split("=", 1)[0]
                if flag.startswith("--") and flag not in self._option_string_actions:
                    self.error(f"unrecognized argument {flag}{did_you_mean(flag, self._option_string_actions)}")
        return super().parse_known_args(args, namespace)

    def _check_value(self, action: argparse.Action, value: Any) -> None:
        if action.choices is not None and value not in action.choices:
            shown = ", ".join(map(repr, action.choices))
            raise argparse.ArgumentError(action, f"invalid choice: {value!r}{did_you_mean(value, action.choices)}; choose from {shown}")

    def error(self, message: str) -> typing.NoReturn:
        """Print one line naming the problem (no usage block) and exit with status 2."""
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (see {self.prog} --help)\n")


def _int_at_least(low: int, text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"must be an integer >= {low}, got {value}")
    return value


def positive_int(text: str) -> int:
    """argparse ``type``: an integer >= 1 (a count of steps, workers, logs), else a usage error naming the flag."""
    return _int_at_least(1, text)


def non_negative_int(text: str) -> int:
    """argparse ``type``: an integer >= 0 (a count that may be zero, a seed), else a usage error naming the flag."""
    return _int_at_least(0, text)


def positive_float(text: str) -> float:
    """argparse ``type``: a finite number > 0 (a rate, a frame rate), else a usage error naming the flag."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def flag_name(name: str) -> str:
    """The command-line flag of field ``name``: ``batch_size`` -> ``--batch-size``."""
    return "--" + name.replace("_", "-")


def flag_fields(cls: type, exclude: Iterable[str] = ()) -> list[dataclasses.Field]:
    """The fields of ``cls`` that get a flag: every ``init`` field not excluded whose type a flag can hold (no nested dataclass)."""
    hints, skip = _type_hints(cls), set(exclude)
    return [f for f in dataclasses.fields(cls) if f.init and f.name not in skip and _flag_type(hints[f.name]) is not None]


def _flag_type(tp: Any) -> tuple[Any, Any] | None:
    """``(item type, nargs)`` of a flag holding ``tp``, or ``None`` when no flag can (a nested dataclass, a mapping)."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (Union, types.UnionType):
        rest = [a for a in args if a is not type(None)]
        return _flag_type(rest[0]) if len(rest) == 1 else None
    if origin in (tuple, frozenset, set, list):
        if origin is tuple and args and args[-1] is not Ellipsis:
            items = set(args)
            return (args[0], len(args)) if len(items) == 1 and _flag_type(args[0]) == (args[0], None) else None
        item = args[0] if args else str
        return (item, "*") if _flag_type(item) == (item, None) else None
    if origin is Literal or tp in (bool, int, float, str, Path) or (isinstance(tp, type) and issubclass(tp, enum.Enum)):
        return tp, None
    return None


def _parse_bool(text: str) -> bool:
    low = text.lower()
    if low in ("true", "yes", "1"):
        return True
    if low in ("false", "no", "0"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


def _show(value: Any) -> str:
    if isinstance(value, (tuple, list, frozenset, set)):
        items = sorted(value) if isinstance(value, (frozenset, set)) else value
        return " ".join(_show(v) for v in items) if items else "(none)"
    return value.value if isinstance(value, enum.Enum) else str(value)


def add_config_flags(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup, cls: type, defaults: Any = None, exclude: Iterable[str] = ()
) -> None:
    """Add one flag per field of the dataclass ``cls`` (see :func:`flag_fields`) to ``parser``.

    The flag is :func:`flag_name` of the field, its ``dest`` the field name, its help the field's attribute
    docstring followed by its value in ``defaults`` (an instance of ``cls``, or a mapping label -> instance
    where the default depends on another flag, shown as ``label, label: value; label: value``; default: the
    field's default; a field without one gets a required flag). A flag left out leaves no attribute, so
    :func:`config_from_args` keeps the base config's value. Literal and enum fields (and
    ``metadata=choices(...)``) get ``choices``; a tuple field takes its items after the flag (``--horizons-s
    1 2 3``; a variable-length one also collects repeats, ``--without safety --without comfort``); a bool
    field takes ``true`` or ``false``, and alone means ``true`` (``--no-4d``).
    """
    docs, hints = field_docs(cls), _type_hints(cls)
    for f in flag_fields(cls, exclude):
        item, nargs = _flag_type(hints[f.name])  # type: ignore[misc]
        kwargs: dict[str, Any] = {"dest": f.name, "default": argparse.SUPPRESS}
        default: Any
        if isinstance(defaults, Mapping):
            labels: dict[str, list[str]] = {}
            for label, d in defaults.items():
                labels.setdefault(_show(getattr(d, f.name)), []).append(label)
            default = next(iter(labels)) if len(labels) == 1 else "; ".join(f"{', '.join(k)}: {v}" for v, k in labels.items())
        else:
            default = getattr(defaults, f.name) if defaults is not None else _field_default(f)
        allowed = f.metadata.get(CHOICES)
        if typing.get_origin(item) is Literal:
            allowed = typing.get_args(item)
            item = type(allowed[0])
        if isinstance(item, type) and issubclass(item, enum.Enum):
            allowed = tuple(m.value for m in item)
            item = type(allowed[0])
        kwargs["type"] = _parse_bool if item is bool else item
        if allowed is not None:
            kwargs["choices"] = allowed
        if item is bool and nargs is None:
            kwargs.update(nargs="?", const=True)
        elif nargs == "*":
            kwargs.update(nargs="+", action="extend")
        elif nargs is not None:
            kwargs["nargs"] = nargs
        if allowed is None and item in (bool, int, float):
            kwargs["metavar"] = {bool: "BOOL", int: "N", float: "X"}[item]
        help_text = docs.get(f.name, f.name.replace("_", " "))
        if default is dataclasses.MISSING:
            kwargs["required"] = True
        else:
            help_text += f" (default: {_show(default)})"
        kwargs["help"] = help_text.replace("%", "%%")
        parser.add_argument(flag_name(f.name), **kwargs)


def _field_default(f: dataclasses.Field) -> Any:
    """The default of field ``f``, or ``dataclasses.MISSING`` when it has none."""
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return f.default


def config_from_args(cls: type[_T], args: argparse.Namespace, base: _T | None = None, exclude: Iterable[str] = ()) -> _T:
    """``base`` (default: the fields' defaults) with every field whose flag :func:`add_config_flags` added was given in ``args``.

    ``exclude`` must be the one given to :func:`add_config_flags`. The result is validated by
    ``cls``; a bad value is a :class:`ConfigError` naming the flag (``field 'steps'``, ``Class.steps``
    or a bare ``steps`` before "must" in the message become ``--steps``).
    """
    given = {f.name: getattr(args, f.name) for f in flag_fields(cls, exclude) if hasattr(args, f.name)}
    try:
        return from_dict(cls, given, "command line", base=base)
    except ConfigError as err:
        text = str(err)
        for name in given:
            text = re.sub(rf"field {re.escape(repr(name))}|(?<![\w.-])(?:\w+\.)?{re.escape(name)}(?= must)", flag_name(name), text)
        raise ConfigError(text) from None
