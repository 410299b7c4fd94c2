"""Spec overrides and TOML files: ``KEY=VALUE`` overrides (read and written), reading a TOML spec.

A dotted key addresses a value of the spec's TOML (``rod.links=40``; a numeric part indexes a list,
``rod.segments.1.links=30``); the value is a TOML literal. :func:`overrides_for` writes Python values
back as such overrides (the sweep's design points). Errors are :class:`~prb_swim.core.errors.SpecError`
naming the key or file.
"""
from __future__ import annotations

import copy
import json
import math
import os
import re
import tomllib
from typing import Any

from prb_swim.core.errors import InputError, SpecError
from prb_swim.core.io import MAX_NESTING, check_depth, read_text

__all__ = ["parse_value", "apply_overrides", "read_toml", "toml_literal", "overrides_for"]


#: One part of a dotted key: a bare TOML key (ASCII letters, digits, ``_`` and ``-``); a list index
#: is ASCII digits (``str.isdigit`` would accept "²").
_KEY_PART = re.compile(r"[A-Za-z0-9_-]+")
_INDEX = re.compile(r"[0-9]+")


def _without(msg: str, prefix: str) -> str:
    """``msg`` without a leading ``"PREFIX: "`` (SpecError puts the key back)."""
    return msg[len(prefix) + 2:] if msg.startswith(f"{prefix}: ") else msg


def _loads(text: str, key: str, bad: str, nested: str) -> dict:
    """``tomllib.loads(text)`` nested at most MAX_NESTING deep; SpecError naming ``key`` for a value
    Python cannot convert (``bad`` + why) or one nested too deep (``nested`` + " deeper than ...").
    A TOMLDecodeError passes through (the callers differ on it)."""
    try:
        data = tomllib.loads(text)
    except ValueError as exc:                   # e.g. an integer of more digits than Python converts
        if isinstance(exc, tomllib.TOMLDecodeError):
            raise
        raise SpecError(key, f"{bad}{' '.join(str(exc).split())[:120]}") from None
    except RecursionError:
        raise SpecError(key, f"{nested} deeper than {MAX_NESTING} levels") from None
    try:
        check_depth(data, key)
    except InputError as exc:
        raise SpecError(key, _without(str(exc), key)) from None
    return data


def parse_value(text: str, key: str = "") -> Any:
    """Parse a ``--set`` value as a TOML literal (number, bool, string, list, inline table); text that is
    not one is the string itself. SpecError naming ``key`` for a line break or nesting deeper than
    :data:`prb_swim.core.io.MAX_NESTING`."""
    if "\n" in text or "\r" in text:
        raise SpecError(key, "a --set value must be on one line")
    try:
        return _loads(f"v = {text}", key, "cannot read the value: ", "value nested")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(data: dict, overrides) -> dict:
    """Return a copy of ``data`` with dotted ``KEY=VALUE`` overrides applied.

    ``rod.links=40`` sets data["rod"]["links"]; a numeric part indexes a list
    (``rod.segments.1.links=30``). Missing tables are created; unknown keys are caught by validation.
    """
    data = copy.deepcopy(data)
    for item in overrides or ():
        if "=" not in item:
            raise SpecError(item, "an override must look like KEY=VALUE")
        key, text = item.split("=", 1)
        parts = key.strip().split(".")
        if not all(parts):
            raise SpecError(key, "bad dotted key")
        bad = [p for p in parts if not _KEY_PART.fullmatch(p)]
        if bad:
            raise SpecError(key.strip(), f"bad dotted key: {bad[0]!r} is not a key (ASCII letters, digits, _ and -) "
                                         "or a list index (ASCII digits)")
        node: Any = data
        for j, p in enumerate(parts[:-1]):
            where = ".".join(parts[: j + 1])
            if isinstance(node, list):
                if not _INDEX.fullmatch(p) or int(p) >= len(node):
                    raise SpecError(where, "no such list element")
                node = node[int(p)]
            elif isinstance(node, dict):
                if p not in node:
                    node[p] = {}
                node = node[p]
            else:
                raise SpecError(where, "is not a table")
        last = parts[-1]
        if isinstance(node, list):
            if not _INDEX.fullmatch(last) or int(last) >= len(node):
                raise SpecError(key, "no such list element")
            node[int(last)] = parse_value(text.strip(), key.strip())
        elif isinstance(node, dict):
            node[last] = parse_value(text.strip(), key.strip())
        else:
            raise SpecError(key, "is not a table")
    return data


def read_toml(path: str, what: str = "spec") -> dict:
    """Read a TOML file (a regular file of at most :data:`prb_swim.core.io.MAX_TEXT_BYTES`, UTF-8 with an
    optional byte-order mark, nested at most :data:`prb_swim.core.io.MAX_NESTING` deep); errors name the
    file."""
    path = os.fspath(path)
    try:
        text = read_text(path, what, missing="file")
    except InputError as exc:
        raise SpecError(path, _without(str(exc), path)) from None
    try:
        return _loads(text, path, "broken TOML: ", "nested")
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(path, f"broken TOML: {exc}") from None


def toml_literal(v) -> str:
    """``v`` (str, bool, int, float, list, dict) as a TOML literal, for a ``KEY=VALUE`` override."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)      # a valid TOML basic string
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_literal(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{json.dumps(str(k), ensure_ascii=False)} = {toml_literal(x)}"
                                for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} value {v!r} as a spec override")


def overrides_for(values: dict) -> list:
    """``values`` (dotted key -> Python value) as ``KEY=VALUE`` spec overrides."""
    return [f"{k}={toml_literal(v)}" for k, v in values.items()]
