"""Checks numpydoc docstrings against signatures, as python-control's docstring test does.

Reusable for any public API (``vcontroller.csi``, the ``vcontroller.Station`` facade, ...)::

    import docstring_check as dc

    ITEMS = dc.api_items(vcontroller.csi)

    @pytest.mark.parametrize(("name", "obj"), ITEMS, ids=[name for name, _ in ITEMS])
    def test_docstring(name, obj):
        assert dc.problems(name, obj) == []

The rules, for every public function, method, static/class method and class:

* it has a docstring;
* the names in its ``Parameters`` section are exactly the signature's parameters, in order
  (``self``/``cls`` excluded; ``*args``/``**kwargs`` are written with their stars); a
  callable without parameters needs no section.  A class documents its constructor's
  parameters in the class docstring (numpydoc's convention), except an enum or an
  exception whose constructor it inherits;
* a callable that takes parameters and returns a value (a return annotation other than
  ``None``) has a ``Returns`` (or ``Yields``) section.  A value without parameters (a getter,
  a property) is described by its summary line.

The parser is a small one written here (no numpydoc dependency): a section is a title line
followed by a line of dashes; a parameter entry is a line at the section's indentation,
``name : type`` or ``name``, or several names ``a, b : type``.
"""

from __future__ import annotations

import enum
import inspect
import re
from collections.abc import Callable, Iterable, Iterator
from types import ModuleType
from typing import Any

__all__ = [
    "api_items",
    "documented_parameters",
    "problems",
    "sections",
    "signature_parameters",
]

_ENTRY = re.compile(r"^(\*{0,2}[A-Za-z_]\w*(?:\s*,\s*\*{0,2}[A-Za-z_]\w*)*)\s*(?::.*)?$")


def sections(doc: str) -> dict[str, list[str]]:
    """Split a docstring into its numpydoc sections.

    Parameters
    ----------
    doc : str
        The raw docstring (``inspect.cleandoc`` is applied).

    Returns
    -------
    dict of str to list of str
        Section title -> its lines (without the title and the dashes); the text before the
        first section is under ``""``.
    """
    lines = inspect.cleandoc(doc).splitlines()
    out: dict[str, list[str]] = {"": []}
    current = ""
    i = 0
    while i < len(lines):
        line = lines[i]
        nxt = lines[i + 1] if i + 1 < len(lines) else ""
        title = line.strip()
        dashes = nxt.strip()
        if title and dashes and set(dashes) == {"-"} and len(dashes) >= len(title):
            current = title
            out[current] = []
            i += 2
            continue
        out[current].append(line)
        i += 1
    return out


def documented_parameters(doc: str, section: str = "Parameters") -> list[str]:
    """The parameter names a docstring's ``Parameters`` (or other) section documents.

    Parameters
    ----------
    doc : str
        The raw docstring.
    section : str
        The section to read, e.g. ``"Parameters"`` or ``"Other Parameters"``.

    Returns
    -------
    list of str
        The names in order, with the stars of ``*args``/``**kwargs``; empty without the
        section.
    """
    body = sections(doc).get(section)
    if not body:
        return []
    indents = [len(line) - len(line.lstrip()) for line in body if line.strip()]
    if not indents:
        return []
    base = min(indents)
    names: list[str] = []
    for line in body:
        if not line.strip() or len(line) - len(line.lstrip()) != base:
            continue
        match = _ENTRY.match(line.strip())
        if match is None:
            names.append(f"<unparsed entry {line.strip()!r}>")
            continue
        names += [n.strip() for n in match.group(1).split(",")]
    return names


def signature_parameters(func: Callable[..., Any]) -> list[str]:
    """A callable's parameter names as a numpydoc section writes them.

    Parameters
    ----------
    func : callable
        A function, bound or unbound method, or class (its constructor).

    Returns
    -------
    list of str
        The names in order without ``self``/``cls``, ``*args`` and ``**kwargs`` with their
        stars.
    """
    sig = inspect.signature(func)
    names = []
    for i, p in enumerate(sig.parameters.values()):
        if i == 0 and p.name in ("self", "cls"):
            continue
        if p.kind is p.VAR_POSITIONAL:
            names.append(f"*{p.name}")
        elif p.kind is p.VAR_KEYWORD:
            names.append(f"**{p.name}")
        else:
            names.append(p.name)
    return names


def _returns_value(func: Callable[..., Any]) -> bool:
    annotation = inspect.signature(func).return_annotation
    if annotation is inspect.Signature.empty:
        return False
    return annotation not in (None, "None", type(None))


def _inherits_constructor(cls: type) -> bool:
    """Enums, and exceptions without their own ``__init__``, take no documented arguments."""
    if issubclass(cls, enum.Enum):
        return True
    return issubclass(cls, BaseException) and "__init__" not in vars(cls)


def problems(name: str, obj: Any) -> list[str]:
    """What is wrong with one API item's docstring (empty when it follows the rules).

    Parameters
    ----------
    name : str
        The item's name, used in the messages (e.g. ``"Ramp.setRampTime"``).
    obj : object
        A function, method, property or class (classes are checked for their constructor's
        parameters; their methods are separate items, see ``api_items``).

    Returns
    -------
    list of str
        One message per problem.
    """
    if isinstance(obj, property):
        return [] if obj.__doc__ and obj.__doc__.strip() else [f"{name}: no docstring"]
    doc = inspect.getdoc(obj) if inspect.isclass(obj) else obj.__doc__
    if inspect.isclass(obj) and obj.__doc__ is None:
        doc = None  # do not accept the docstring of a base class
    if not doc or not doc.strip():
        return [f"{name}: no docstring"]
    out: list[str] = []
    if inspect.isclass(obj):
        if _inherits_constructor(obj):
            return out
        try:
            wanted = signature_parameters(obj)
        except (TypeError, ValueError):
            return out  # a builtin constructor without a signature
        returns = False
    else:
        wanted = signature_parameters(obj)
        returns = _returns_value(obj)
    documented = documented_parameters(doc)
    if documented != wanted:
        missing = [p for p in wanted if p not in documented]
        extra = [p for p in documented if p not in wanted]
        detail = []
        if missing:
            detail.append(f"undocumented {missing}")
        if extra:
            detail.append(f"documented but not in the signature {extra}")
        if not detail:
            detail.append(f"order {documented} differs from the signature's {wanted}")
        out.append(f"{name}: Parameters section: {'; '.join(detail)}")
    if returns and wanted:
        found = sections(doc)
        if not (found.get("Returns") or found.get("Yields")):
            out.append(f"{name}: returns a value but has no Returns section")
    return out


def _members(cls: type) -> Iterator[tuple[str, Any]]:
    for attr, value in vars(cls).items():
        if attr.startswith("_"):
            continue
        if isinstance(value, staticmethod | classmethod):
            yield attr, getattr(cls, attr)
        elif isinstance(value, property) or inspect.isfunction(value):
            yield attr, value


def api_items(module: ModuleType, names: Iterable[str] | None = None) -> list[tuple[str, Any]]:
    """Every public item of a module to check: its functions, classes and their methods.

    Parameters
    ----------
    module : module
        The module whose API is checked.
    names : iterable of str, optional
        The public names to check; default ``module.__all__``.

    Returns
    -------
    list of (str, object)
        ``("Class", cls)``, ``("Class.method", function)``, ``("function", function)``
        pairs; names bound to something other than a function or class (constants) are
        skipped.
    """
    out: list[tuple[str, Any]] = []
    for public in module.__all__ if names is None else names:
        obj = getattr(module, public)
        if inspect.isclass(obj):
            out.append((public, obj))
            out += [(f"{public}.{attr}", member) for attr, member in _members(obj)]
        elif inspect.isfunction(obj):
            out.append((public, obj))
    return out

