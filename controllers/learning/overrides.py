"""``--set FIELD=VALUE`` overrides of a trainer's configuration, checked against each field's type.

``FIELD`` is a path ``group.name`` (``optim.gamma``) or, as before the configurations were grouped,
the bare name (``gamma``; names are unique across groups). ``VALUE`` is JSON (a value that is not
JSON is taken as a string); it must have the field's type: ``gamma=abc`` or ``lr_actor=nan`` is
refused naming the field and the type expected.
"""

from __future__ import annotations

import json
import math
import types
from dataclasses import fields, is_dataclass
from typing import TYPE_CHECKING, Any, Union, get_args, get_origin, get_type_hints

from exo_pin.exceptions import ExoPinError

if TYPE_CHECKING:
    from controllers.learning.config import TrainingConfig

#: Field types in words, for messages.
_TYPE_WORDS = {float: "a finite number (float)", int: "an integer", bool: "true or false"}


def _type_name(hint: Any) -> str:
    """A field type in words (``an integer``, ``tuple[float, float]``, ``str``)."""
    if hint in _TYPE_WORDS:
        return _TYPE_WORDS[hint]
    if get_origin(hint) is not None:
        return str(hint).replace("typing.", "")
    return str(getattr(hint, "__name__", hint))


def _coerce(item: str, key: str, value: Any, hint: Any) -> Any:
    """``value`` (parsed JSON) as the field's type ``hint``, or an error naming key and type."""
    origin, targs = get_origin(hint), get_args(hint)
    wanted = _type_name(hint)
    bad = ExoPinError(
        f"--set {item!r}: {key} expects {wanted}; got {type(value).__name__} {value!r}"
    )
    if origin in (types.UnionType, Union):
        if value is None and type(None) in targs:
            return None
        for option in targs:
            if option is type(None):
                continue
            try:
                return _coerce(item, key, value, option)
            except ExoPinError:
                continue
        raise bad
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise bad
        if len(targs) == 2 and targs[1] is Ellipsis:
            return tuple(_coerce(item, key, v, targs[0]) for v in value)
        if len(value) != len(targs):
            raise ExoPinError(
                f"--set {item!r}: {key} expects {len(targs)} values ({wanted}); got {len(value)}"
            )
        return tuple(_coerce(item, key, v, t) for v, t in zip(value, targs, strict=True))
    if hint is bool:
        if not isinstance(value, bool):
            raise bad
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise bad
        if not math.isfinite(value):
            raise bad
        return float(value)
    if hint is str:
        return value if isinstance(value, str) else json.dumps(value)
    return value


def field_types(config_cls: type[TrainingConfig]) -> dict[str, Any]:
    """Each field's bare name -> its type, over the run-level fields and every group's."""
    top = get_type_hints(config_cls)
    out: dict[str, Any] = {}
    for f in fields(config_cls):
        hint = top[f.name]
        if isinstance(hint, type) and is_dataclass(hint):
            out.update(get_type_hints(hint))
        else:
            out[f.name] = hint
    return out


def parse_set(items: list[str], config_cls: type[TrainingConfig]) -> dict[str, Any]:
    """``["FIELD=JSON", ...]`` -> overrides of ``config_cls``'s fields, each of the field's type.

    The result is keyed by the bare names, so a later option overrides an earlier one; JSON lists
    become tuples.

    Raises:
        ExoPinError: an unknown field (the valid names listed), a value of another type
            (``gamma=abc``) or a non-finite number (``lr_actor=nan``), naming the field and the
            type expected.
    """
    paths = config_cls.field_paths()
    hints = field_types(config_cls)
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or key not in paths:
            raise ExoPinError(
                f"--set {item!r}: expected FIELD=VALUE with FIELD one of "
                f"{config_cls.documented_names()} (or the bare name after the dot)"
            )
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
        name = paths[key][1]
        if name in hints:
            out[name] = _coerce(item, key, value, hints[name])
        else:
            out[name] = tuple(value) if isinstance(value, list) else value
    return out
