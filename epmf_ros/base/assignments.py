"""`NAME=VALUE` command-line settings of a dataclass's fields (`epmf export --set`, `epmf sim --place`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

from epmf_ros.base.errors import InputError


def field_types(cls: type) -> dict[str, type]:
    """Each field of a dataclass and the type of its default (int, float or str), in declaration order."""
    return {f.name: type(f.default) for f in dataclasses.fields(cls)}


def parse_assignments(items: list[str], option: str, types: Mapping[str, type]) -> dict:
    """NAME=VALUE strings to {name: value}, each value converted to its name's type; one-line errors that
    name the option, the item and the names allowed."""
    values = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or name not in types:
            raise InputError(f"{option} {item}: expected NAME=VALUE with NAME one of {', '.join(types)}")
        try:
            values[name] = types[name](text)
        except ValueError:
            raise InputError(f"{option} {item}: {text!r} is not a {types[name].__name__}") from None
    return values
