"""How a stage's part declares its settings: `setting` (a dataclass field with its help, allowed
values, the old names its values are read under, and its place in the flat lists), `choice`
(the one-line check of a value against its allowed ones), and `compose` (one flat dataclass
from several parts' settings: the trace's `TraceParams`). The CLI flags, sweep keys, row columns
and docs are read from the composed fields."""
from __future__ import annotations

import dataclasses
from dataclasses import field, fields, make_dataclass

from .errors import SSCTError

LAST = 10_000          # the place of a field that names none: after every placed one, in part order


def setting(default, help: str, choices=None, aliases: dict | None = None, place: int | None = None):
    """A settings field: its default, `help` (one line: the CLI's and docs'), `choices` (allowed
    values, or None), `aliases` (old value -> its name now), `place` (its position in the composed
    class: flags, sweep keys and row columns follow it)."""
    return field(default=default, metadata={"help": help, "choices": tuple(choices) if choices else None,
                                            "aliases": aliases or {}, "place": LAST if place is None else place})


def choice(name: str, value, choices, what: str | None = None) -> None:
    """SSCTError "NAME: unknown WHAT 'VALUE', choose one of A, B" unless `value` is one of them."""
    if value not in choices:
        raise SSCTError(f"{name}: unknown {what or name} '{value}', choose one of {', '.join(choices)}")


def compose(name: str, parts, module: str, namespace: dict) -> type:
    """A dataclass `name` with every field of the `parts` (settings dataclasses), sorted by
    their place (ties: part order); a field name two parts declare is an error. `namespace`:
    its methods."""
    seen, items = {}, []
    for i, part in enumerate(parts):
        for j, f in enumerate(fields(part)):
            if f.name in seen:
                raise SSCTError(f"{name}: setting '{f.name}' is declared by {seen[f.name]} and {part.__qualname__}")
            seen[f.name] = part.__qualname__
            items.append(((f.metadata.get("place", LAST), i, j), f))
    cls = make_dataclass(name, [(f.name, f.type, field(default=f.default, metadata=f.metadata))
                                for _, f in sorted(items, key=lambda t: t[0])], namespace=namespace)
    cls.__module__ = module
    return cls


def part_of(part, values) -> object:
    """An instance of settings class `part` with its fields' values taken from `values`."""
    return part(**{f.name: getattr(values, f.name) for f in dataclasses.fields(part)})
