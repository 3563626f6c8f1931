"""House rules that stay true (docs: README.md "Layout"; the house style's small things).

Checked by reading the source with ``ast``, never by importing it: every public module
declares ``__all__`` with names it defines; one "did you mean" (only vcontroller/text.py uses
difflib); one logging style (``log=`` callables, never ``logging``); code cites the project's
docs, not issue numbers; a lower room never imports a higher one.  Then the shared helpers
themselves: the did-you-mean styles, the TOML writer, the line buffer, the literal writer.
"""

from __future__ import annotations

import ast
import math
import re
import tomllib
from pathlib import Path

import pytest

from vcontroller.calc.values import lit, py_literal
from vcontroller.csi.protocol import LineBuffer as CsiLineBuffer
from vcontroller.csi.protocol import ProtocolError
from vcontroller.lines import LineBuffer, LineTooLong
from vcontroller.ports.console import MAX_LINE, _LineBuffer
from vcontroller.record.provenance import to_toml
from vcontroller.text import did_you_mean, toml_document

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "vcontroller"
MODULES = sorted(PACKAGE.rglob("*.py"))

# Which rooms a room may import (README.md "Layout"), lowest first.  A room is a subpackage
# (calc, station, ...) or a top-level module (text, units, api, ...).
SHARED = {"text", "units", "lines", "log"}
ALLOWED: dict[str, set[str]] = {
    "text": set(),
    "lines": set(),
    "log": set(),
    "units": {"text"},
    "calc": SHARED,
    "csi": SHARED,  # the CSI client runs without a station: never ports or station
    "record": SHARED,  # recordings are read without a station: never station or commands
    # hybrid/margin.py measures the station's response with ident's and tune's tests
    "hybrid": SHARED | {"calc", "csi", "station", "loop", "ports", "record", "api", "ident",
                        "tune"},
    "station": SHARED | {"calc"},
    "loop": SHARED | {"calc", "station"},
    "ports": SHARED | {"calc", "csi", "station"},
    "api": SHARED | {"calc", "csi", "station", "loop", "ports", "record"},
    "ident": SHARED | {"calc", "station", "loop", "record", "api"},
    "tune": SHARED | {"calc", "station", "loop", "record", "api", "ident"},
    "commands": SHARED | {"calc", "csi", "station", "loop", "ports", "record", "api", "ident",
                          "tune", "hybrid"},
    "cli": SHARED | {"commands"},
    "__main__": {"cli"},
}
# the loop drives a station through the StationControl protocol, not the concrete runtime
FORBIDDEN_MODULES = {"loop": {"vcontroller.station.runtime"}}


def _name(path: Path) -> str:
    parts = path.relative_to(REPO).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _room(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""  # "" is the package itself


def _is_public(path: Path) -> bool:
    parts = path.relative_to(PACKAGE).with_suffix("").parts
    return all(not p.startswith("_") or p == "__init__" for p in parts)


def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(encoding="utf-8"), str(path))


def _imports(path: Path, here: str | None = None) -> list[tuple[int, str]]:
    """(line, module) for every import in the file, nested and lazy ones too."""
    here = here or _name(path)
    package = here if path.name == "__init__.py" else here.rpartition(".")[0]
    out = []
    for node in ast.walk(_tree(path)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            out.append((node.lineno, module))
            for a in node.names:  # `from vcontroller import units` imports a module too
                sub = PACKAGE.parent.joinpath(*f"{module}.{a.name}".split("."))
                if sub.with_suffix(".py").exists() or (sub / "__init__.py").exists():
                    out.append((node.lineno, f"{module}.{a.name}"))
    return out


def _defined(tree: ast.Module) -> set[str]:
    """Names bound at module level (definitions, assignments, imports, also under if/try)."""
    names: set[str] = set()
    body = list(tree.body)
    while body:
        node = body.pop()
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            names.add(node.name)
        elif isinstance(node, ast.Assign | ast.AnnAssign | ast.AugAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for t in targets:
                names |= {n.id for n in ast.walk(t) if isinstance(n, ast.Name)}
        elif isinstance(node, ast.Import | ast.ImportFrom):
            names |= {(a.asname or a.name).split(".")[0] for a in node.names}
        elif isinstance(node, ast.If | ast.Try | ast.With):
            for field in ("body", "orelse", "finalbody", "handlers"):
                body += getattr(node, field, [])
        elif isinstance(node, ast.ExceptHandler):
            body += node.body
    return names


def _all(tree: ast.Module) -> list[str] | None:
    for node in tree.body:
        targets = (node.targets if isinstance(node, ast.Assign)
                   else [node.target] if isinstance(node, ast.AnnAssign) else [])
        if any(isinstance(t, ast.Name) and t.id == "__all__" for t in targets):
            return list(ast.literal_eval(node.value))
    return None


def test_the_package_is_there() -> None:
    names = {_name(p) for p in MODULES}
    assert {"vcontroller.text", "vcontroller.lines", "vcontroller.log",
            "vcontroller.calc.compiler", "vcontroller.station.runtime"} <= names


def test_every_public_module_declares_all_with_names_it_defines() -> None:
    problems = []
    for path in filter(_is_public, MODULES):
        tree = _tree(path)
        names = _all(tree)
        if names is None:
            problems.append(f"{path.relative_to(REPO)}: no __all__")
            continue
        lazy = {"__getattr__"} & _defined(tree)  # a package that imports its names on use
        missing = [n for n in names if n not in _defined(tree) and not lazy]
        if missing:
            problems.append(f"{path.relative_to(REPO)}: __all__ names {missing} it does not define")
        if len(set(names)) != len(names):
            problems.append(f"{path.relative_to(REPO)}: __all__ lists a name twice")
    assert problems == []


def test_only_text_py_uses_difflib() -> None:
    users = [f"{p.relative_to(REPO)}:{line}" for p in MODULES for line, m in _imports(p)
             if m.split(".")[0] == "difflib" and p != PACKAGE / "text.py"]
    assert users == [], "use vcontroller.text.did_you_mean / close_matches"


def test_no_module_uses_logging() -> None:
    users = [f"{p.relative_to(REPO)}:{line}" for p in MODULES for line, m in _imports(p)
             if m.split(".")[0] == "logging"]
    assert users == [], "take a log: Callable[[str], None] (vcontroller/log.py)"


@pytest.mark.parametrize("folder", ["vcontroller", "tools", "calcs", "docs", "examples"])
def test_code_and_docs_cite_the_docs_not_issue_numbers(folder: str) -> None:
    pattern = re.compile(r"\bissues?\s*#?\s*\d", re.IGNORECASE)
    hits = []
    for path in sorted((REPO / folder).rglob("*")):
        if path.suffix not in (".py", ".md", ".calc", ".toml") or "__pycache__" in path.parts:
            continue
        for k, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if pattern.search(line):
                hits.append(f"{path.relative_to(REPO)}:{k}: {line.strip()}")
    assert hits == []


def test_a_lower_room_never_imports_a_higher_one() -> None:
    problems = []
    for path in MODULES:
        here = _name(path)
        room = _room(here)
        if room == "":
            continue  # vcontroller/__init__.py: the lazy facade names what lies above it
        assert room in ALLOWED, f"{here}: a new room; add it to ALLOWED (README.md Layout)"
        for line, module in _imports(path):
            if module.split(".")[0] != "vcontroller":
                continue
            target = _room(module)
            if target in ("", room):
                continue  # the package itself (its __version__), or the room's own modules
            if target not in ALLOWED[room]:
                problems.append(f"{path.relative_to(REPO)}:{line}: {room} imports {module}")
            if any(module == f or module.startswith(f + ".")
                   for f in FORBIDDEN_MODULES.get(room, ())):
                problems.append(f"{path.relative_to(REPO)}:{line}: {room} imports {module}")
    assert problems == []


def test_the_import_check_sees_lazy_relative_and_module_imports(tmp_path: Path) -> None:
    """The checker itself: an import inside a function counts, a relative one resolves,
    ``from vcontroller import units`` is an import of vcontroller.units."""
    probe = tmp_path / "probe.py"
    probe.write_text("from vcontroller import __version__, units\n"
                     "def f():\n    import difflib\n    from ..station import runtime\n")
    found = [m for _line, m in _imports(probe, here="vcontroller.loop.probe")]
    assert found == ["vcontroller", "vcontroller.units", "difflib", "vcontroller.station",
                     "vcontroller.station.runtime"]


# ------------------------------------------------------------------ the shared helpers
def test_did_you_mean_keeps_each_call_sites_style() -> None:
    assert did_you_mean("Forse", ["Force", "Displacement"]) == "did you mean 'Force'?"
    assert did_you_mean("force", ["Force"], quote='"') == 'did you mean "Force"?'  # case first
    assert (did_you_mean("Lenght", ["Angle", "Length", "LengthRate"], n=3, quote="", sep=", ")
            == "did you mean Length, LengthRate?")
    assert did_you_mean("xyz", ["Force"]) == ""


def test_the_messages_of_the_former_copies_are_unchanged() -> None:
    from vcontroller import units
    from vcontroller.calc import compile_source

    with pytest.raises(units.UnitError,
                       match=r"^unknown dimension 'Lenght'; did you mean Length, LengthRate\?$"):
        units.canonical_dimension("Lenght")
    def calc_hint(source: str) -> str:
        bag = compile_source(source, signals={"Force", "Out", "f"}, writable={"Out"}).bag
        return bag.render().splitlines()[0]

    assert calc_hint("Out = Forse;").endswith("""unknown signal "Forse"; did you mean 'Force'?""")
    # one helper: the same letters in another case come first everywhere, short names too
    assert calc_hint("Out = F;").endswith("""unknown signal "F"; did you mean 'f'?""")


def test_the_toml_writer_reads_back() -> None:
    d = {
        "station": {"name": 'q"uote\\ new\nline \u00e9 \x7f', "system_rate": 1024},
        "a key": {"x.y": [1, 2.5, -0.0, math.inf, True], "nested": {"deep": [[1.0, 2.0]]}},
        "rows": [{"bind": {"In put": "Out", "k": 2.0}, "m": [{"i": 1}, 3]}, {"n": "x"}],
        "empty": [],
        "inline": [{}, {"a": 1}, 2],
        "table": {},
    }
    assert tomllib.loads(toml_document(d)) == d
    assert to_toml(d) == toml_document(d)  # the recording's writer is the same one
    assert math.isnan(tomllib.loads(toml_document({"v": math.nan}))["v"])
    with pytest.raises(TypeError, match="cannot write set"):
        toml_document({"s": {1, 2}})


def test_the_line_buffer_holds_a_partial_line_and_limits_any_split() -> None:
    buf = LineBuffer(max_line=8)
    assert buf.feed(b"ab") == [] and buf.buffered == 2
    assert buf.feed(b"c\r\n\nd") == [b"abc\r", b""] and buf.buffered == 1
    with pytest.raises(LineTooLong, match="exceeds 8"):
        LineBuffer(max_line=8).feed(b"12345678\n")  # 9 bytes with its LF, in one piece
    split = LineBuffer(max_line=8)
    split.feed(b"1234")
    with pytest.raises(LineTooLong, match="without LF"):
        split.feed(b"5678")  # the same line in two pieces: refused as early as it can be
    split.clear()
    assert split.feed(b"ok\n") == [b"ok"]


def test_the_csi_and_the_console_frame_lines_their_own_way() -> None:
    raw = b"one\r\n  \r\n\xff two\r\r\n"
    assert CsiLineBuffer(64).feed(raw) == [b"one", b"\xff two\r"]  # blanks skipped, one CR
    assert _LineBuffer().lines(raw) == ["one", "  ", "\ufffd two"]  # blanks kept, text
    with pytest.raises(ProtocolError, match="without LF"):
        CsiLineBuffer(64).feed(b"x" * 64)
    console = _LineBuffer()
    assert console.lines(b"x" * MAX_LINE) == []  # MAX_LINE bytes before the LF: one line
    assert console.lines(b"\n") == ["x" * MAX_LINE]
    assert _LineBuffer().lines(b"x" * (MAX_LINE + 1)) is None
    assert _LineBuffer().lines(b"x" * (MAX_LINE + 1) + b"\n") is None  # whole or in pieces


@pytest.mark.parametrize(
    ("value", "code"),
    [(True, "True"), (0, "0"), (-3, "(-3)"), (1.5, "1.5"), (-0.0, "(-0.0)"), (0.1, "0.1"),
     (math.inf, "_inf"), (-math.inf, "(-_inf)"), (math.nan, "_nan"), (1e300, "1e+300")],
)
def test_one_literal_writer_for_generated_code(value: float, code: str) -> None:
    assert py_literal(value) == code
    if not isinstance(value, bool):
        assert lit(value, "int" if isinstance(value, int) else "real").code == code
