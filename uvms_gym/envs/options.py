"""Env arguments: one frozen dataclass of constructor options per env, with per-version defaults.

Each env class names its options class and a defaults instance (``defaults``, one per registered
version). The constructor binds its call against them (:meth:`EnvOptions.bind`, positional
arguments in field order, as a written-out signature would), the env validates the bound options,
pickling rebuilds from :meth:`EnvOptions.kwargs`, and the docstring's Arguments table and the
class's ``inspect.signature`` are generated from the same fields (:func:`with_arguments`,
:func:`signature`, assigned in the class body: ``__doc__ = with_arguments(__doc__, defaults)``).
"""

from __future__ import annotations

import inspect
from dataclasses import MISSING, dataclass, field, fields, replace
from typing import Any, TypeVar

__all__ = ["EnvOptions", "option", "with_arguments", "signature", "arguments_table"]

ARGUMENTS_MARKER = "{ARGUMENTS}"  # the line of an env docstring that the Arguments table replaces

OptionsT = TypeVar("OptionsT", bound="EnvOptions")


def option(default: Any, doc: str, shown: str | None = None) -> Any:
    """A dataclass field with its default, its meaning (the Arguments table) and how the default is shown there."""
    return field(default=default, metadata={"doc": doc, "shown": shown})


@dataclass(frozen=True)
class EnvOptions:
    """Base of the options dataclasses: binding a call, the keyword form, the Arguments table."""

    def bind(self: OptionsT, owner: str, args: tuple, kwargs: dict[str, Any]) -> OptionsT:
        """These defaults with a constructor call's arguments applied (TypeError for a bad call, as Python's)."""
        names = [f.name for f in fields(self)]
        if len(args) > len(names):
            raise TypeError(f"{owner}() takes at most {len(names)} positional arguments ({len(args)} given)")
        given = dict(zip(names, args, strict=False))
        for key, value in kwargs.items():
            if key not in names:
                raise TypeError(f"{owner}() got an unexpected keyword argument {key!r}")
            if key in given:
                raise TypeError(f"{owner}() got multiple values for argument {key!r}")
            given[key] = value
        return replace(self, **given)

    def kwargs(self) -> dict[str, Any]:
        """The options as constructor keywords (shallow: a spec, scene or distribution object is kept as is)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def changed(self, base: EnvOptions) -> dict[str, Any]:
        """The options whose values differ from ``base``'s (a version's defaults against another's)."""
        return {k: v for k, v in self.kwargs().items() if v != getattr(base, k)}


def _shown(f: Any, value: Any) -> str:
    shown = f.metadata.get("shown")
    if shown is not None and value == f.default:
        return shown
    return f'``"{value}"``' if isinstance(value, str) else f"``{value!r}``"


def arguments_table(defaults: EnvOptions) -> str:
    """The Markdown table of every option: name, default (of this version) and meaning."""
    rows = ["| argument | default | meaning |", "|---|---|---|"]
    for f in fields(defaults):
        rows.append(f"| ``{f.name}`` | {_shown(f, getattr(defaults, f.name))} | {f.metadata.get('doc', '')} |")
    return "\n".join(rows)


def signature(defaults: EnvOptions) -> inspect.Signature:
    """The constructor's signature: every option a keyword with this version's default."""
    params = []
    for f in fields(defaults):
        annotation = f.type if f.default is not MISSING else inspect.Parameter.empty
        params.append(
            inspect.Parameter(
                f.name,
                inspect.Parameter.POSITIONAL_OR_KEYWORD,
                default=getattr(defaults, f.name),
                annotation=annotation,
            )
        )
    return inspect.Signature(params)


def with_arguments(doc: str | None, defaults: EnvOptions) -> str:
    """``doc`` with its ``{ARGUMENTS}`` line replaced by the Arguments table of ``defaults`` (same indent)."""
    lines = (doc or "").splitlines()
    for i, line in enumerate(lines):
        if line.strip() == ARGUMENTS_MARKER:
            indent = line[: len(line) - len(line.lstrip())]
            lines[i] = "\n".join(indent + row for row in arguments_table(defaults).splitlines())
            return "\n".join(lines)
    raise AssertionError(f"the docstring has no {ARGUMENTS_MARKER} line")
