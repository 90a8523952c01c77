"""Command-line flags written once: one flag a field of a config dataclass, its help the field's docstring.

`add_field_flags` adds ``--some-field`` for a dataclass's field ``some_field`` with the field's default and its
type (a number, a string, a flag for a bool, several values for a tuple, the inner type of ``X | None``), and
the attribute docstring under the field as its help (`field_docs`), so a config's options, defaults and their
meaning live in one place, as CleanRL's scripts derive theirs from a dataclass. `fields_of` reads the parsed
values back as the dataclass's keyword arguments. Importing this module loads no torch.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import functools
import inspect
import re
import textwrap
from typing import Any

_TYPES: dict[str, type] = {"int": int, "float": float, "str": str}


@functools.cache
def field_docs(cls: type) -> dict[str, str]:
    """``{field: docstring}`` of a dataclass: the string literal right under each annotated field, its lines
    joined and reST markup (``code``, `names`) dropped."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = next(node for node in ast.walk(tree) if isinstance(node, ast.ClassDef)).body
    docs = {}
    for node, after in zip(body, body[1:], strict=False):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant) and isinstance(after.value.value, str)):
            text = " ".join(after.value.value.split())
            docs[node.target.id] = re.sub(r"`+([^`]*)`+", r"\1", text)
    return docs


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def _scalar(annotation: str) -> tuple[type | None, int | None]:
    """The argparse ``(type, nargs)`` of a field annotation (a string, as ``from __future__ import annotations``
    leaves it): ``int``, ``float | None``, ``tuple[float, float]``; ``(None, None)`` where it is none of these."""
    for part in (p.strip() for p in annotation.split("|")):
        if part in _TYPES:
            return _TYPES[part], None
        inner = re.fullmatch(r"tuple\[(.+)\]", part)
        names = [] if inner is None else [t.strip() for t in inner.group(1).split(",")]
        if len(names) > 1 and len(set(names)) == 1 and names[0] in _TYPES:  # tuple[float, float], not tuple[int, ...]
            return _TYPES[names[0]], len(names)
    return None, None


def add_field_flags(parser: argparse.ArgumentParser, cls: type, skip: tuple[str, ...] = (),
                    custom: dict[str, dict[str, Any]] | None = None) -> list[str]:
    """Add a flag for each field of the dataclass ``cls`` not in ``skip``; return their names (the ``dest``s).

    ``custom[name]``: argparse keywords that replace or add to the derived ones (``choices``, a ``type`` that
    parses ``"LOW:HIGH"``, extra ``flags``: a list of option strings, the first the main one). A field whose
    type is none of a number, a string, a bool or a tuple of one of them needs a ``custom`` entry with its type.
    """
    docs, custom = field_docs(cls), custom or {}
    names = []
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        default, extra = _default(f), dict(custom.get(f.name, {}))
        flags = extra.pop("flags", ["--" + f.name.replace("_", "-")])
        kwargs: dict[str, Any] = {"dest": f.name, "default": default,
                                  "help": docs.get(f.name, "").replace("%", "%%")}
        if isinstance(default, bool):
            kwargs["action"] = argparse.BooleanOptionalAction
        else:
            kind, nargs = _scalar(str(f.type))
            if "type" not in extra:  # a custom type parses the whole value
                if kind is None:
                    raise TypeError(f"{cls.__name__}.{f.name}: no flag type for {f.type}; give it in custom")
                kwargs["type"] = kind
                if nargs is not None:
                    kwargs["nargs"] = nargs
        kwargs.update(extra)
        if isinstance(kwargs["default"], tuple):  # the default as it is typed
            kwargs["help"] += f" [default: {' '.join(map(str, kwargs['default']))}]"
        elif kwargs["default"] is None and not re.search(r"[\[(]default[: ]", kwargs["help"]):
            kwargs["help"] += " [default: None]"
        parser.add_argument(*flags, **kwargs)
        names.append(f.name)
    return names


def fields_of(args: argparse.Namespace, names: list[str]) -> dict[str, Any]:
    """The parsed values of the flags `add_field_flags` added, as the dataclass's keyword arguments (lists
    from several values become tuples)."""
    values = {name: getattr(args, name) for name in names}
    return {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
