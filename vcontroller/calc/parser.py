"""Source text -> syntax tree, reporting every syntax problem it can find.

The grammar lives in grammar.lark (LALR, contextual lexer, positions kept).  Before lark sees
the text, a small scan rejects what no token can start with (a stray '$', an unterminated
comment or quoted name) and blanks it out, so one bad character costs one diagnostic instead
of stopping the parse.  Syntax errors are recovered from by inserting a missing ';' when that
is clearly what was meant, else by skipping tokens to the next ';' or '}'.
"""

from __future__ import annotations

import re
from functools import cache
from importlib import resources

from lark import Lark, Token, Transformer, v_args
from lark.exceptions import UnexpectedCharacters, UnexpectedInput, UnexpectedToken, VisitError

from vcontroller.calc import ast, fast_parser
from vcontroller.calc.diagnostics import DiagnosticBag, LineIndex, Span

__all__ = [
    "KEYWORDS",
    "decode_source",
    "parse",
]

_ALLOWED = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_")
_ALLOWED |= set(" \t\r\n\f+-*/%<>=!~&|^?:;,()[]{}.\"")

_READABLE = {
    "SEMICOLON": "';'",
    "COMMA": "','",
    "LPAR": "'('",
    "RPAR": "')'",
    "LSQB": "'['",
    "RSQB": "']'",
    "LBRACE": "'{'",
    "RBRACE": "'}'",
    "COLON": "':'",
    "QMARK": "'?'",
    "ASSIGN": "'='",
    "PLUSEQ": "'+='",
    "MINUSEQ": "'-='",
    "STAREQ": "'*='",
    "SLASHEQ": "'/='",
    "OROR": "'||'",
    "ANDAND": "'&&'",
    "BAR": "'|'",
    "CARET": "'^'",
    "AMP": "'&'",
    "EQ": "'=='",
    "NE": "'!='",
    "LE": "'<='",
    "GE": "'>='",
    "LT": "'<'",
    "GT": "'>'",
    "SHL": "'<<'",
    "SHR": "'>>'",
    "PLUS": "'+'",
    "MINUS": "'-'",
    "STAR": "'*'",
    "SLASH": "'/'",
    "PERCENT": "'%'",
    "BANG": "'!'",
    "TILDE": "'~'",
    "NAME": "a name",
    "QNAME": "a quoted name",
    "INT": "a number",
    "REAL": "a number",
    "REAL_KW": "'real'",
    "INT_KW": "'int'",
    "IF": "'if'",
    "ELSE": "'else'",
    "WHILE": "'while'",
    "FOR": "'for'",
    "BREAK": "'break'",
    "CONTINUE": "'continue'",
    "$END": "end of file",
}
_EXPR_START = {"INT", "REAL", "NAME", "QNAME", "LPAR", "BANG", "TILDE", "PLUS", "MINUS"}
_CAST = {"REAL_KW", "INT_KW"}
_OPERATORS = {
    "AMP", "ANDAND", "BAR", "CARET", "EQ", "GE", "GT", "LE", "LT", "MINUS", "NE", "OROR",
    "PERCENT", "PLUS", "QMARK", "SHL", "SHR", "SLASH", "STAR",
}
_STMT_START = {"IF", "WHILE", "FOR", "LBRACE", "BREAK", "CONTINUE"}
KEYWORDS = frozenset({"real", "int", "if", "else", "while", "for", "break", "continue"})
_MAX_SYNTAX_ERRORS = 50


@cache
def _lark() -> Lark:
    grammar = resources.files("vcontroller.calc").joinpath("grammar.lark").read_text("utf-8")
    return Lark(
        grammar,
        parser="lalr",
        lexer="contextual",
        propagate_positions=True,
        maybe_placeholders=True,
        cache=True,
    )


def decode_source(data: bytes, bag: DiagnosticBag) -> str | None:
    """Turn file bytes into text; binary or non-UTF-8 input becomes a diagnostic."""
    nul = data.find(b"\0")
    if nul >= 0:
        line = data.count(b"\n", 0, nul) + 1
        col = nul - (data.rfind(b"\n", 0, nul) + 1) + 1
        bag.error("file looks binary (it contains a NUL byte)", Span.at(line, col))
        return None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        col = exc.start - (data.rfind(b"\n", 0, exc.start) + 1) + 1
        bag.error(
            f"file is not valid UTF-8 (byte 0x{data[exc.start]:02x} at offset {exc.start})",
            Span.at(line, col),
        )
        return None
    return text[1:] if text.startswith("\ufeff") else text  # a byte-order mark is not code


def _blank(text: str) -> str:
    """``text`` with every character but newlines replaced by a space (positions kept)."""
    return "\n".join(" " * len(part) for part in text.split("\n"))


_PRESCAN = re.compile(
    r'//[^\n]*|/\*|"[^"\n]*"?'
    r'|[^A-Za-z0-9_ \t\r\n\f+\-*/%<>=!~&|^?:;,()\[\]{}."]'
)


def _prescan(text: str, bag: DiagnosticBag, where: LineIndex) -> tuple[str, list[int]]:
    """Blank out comments, and report and blank characters no token can start with.

    Positions stay intact, so lark's line/column numbers are the file's.  One regular
    expression finds everything of interest, so a long script costs C speed, not a Python
    step per character.
    """
    out: list[str] = []  # pieces of the cleaned text
    bad: list[int] = []
    i = 0
    search = _PRESCAN.search
    while True:
        m = search(text, i)
        if m is None:
            out.append(text[i:])
            break
        lo, hi = m.span()
        out.append(text[i:lo])
        tok = m.group()
        if tok.startswith("//"):
            out.append(" " * (hi - lo))
        elif tok == "/*":
            close = text.find("*/", lo + 2)
            if close < 0:
                bag.error("unterminated comment ('/*' without '*/')",
                          Span.at(*where.line_col(lo), 2))
                out.append(_blank(text[lo:]))
                break
            hi = close + 2
            out.append(_blank(text[lo:hi]))
        elif tok[0] == '"':
            if len(tok) < 2 or tok[-1] != '"':
                bag.error("unterminated quoted name (missing closing '\"')",
                          Span.at(*where.line_col(lo)))
                out.append(" " * (hi - lo))
            else:
                out.append(tok)
        else:
            ch = tok
            shown = repr(ch) if ch.isprintable() else f"U+{ord(ch):04X}"
            bag.error(f"unexpected character {shown}", Span.at(*where.line_col(lo)))
            out.append(" ")
            bad.append(lo)
        i = hi
    return "".join(out), bad


_BRACES_SEMI = re.compile(r"[{};]")


def _statement_around(text: str, pos: int) -> tuple[int, int]:
    """The offsets of the statement containing ``pos``, braces kept balanced."""
    start = max(text.rfind(";", 0, pos), text.rfind("{", 0, pos), text.rfind("}", 0, pos)) + 1
    depth = 0
    for m in _BRACES_SEMI.finditer(text, start):  # blanks between are skipped at C speed
        ch, i = m.group(), m.start()
        if ch == "{":
            depth += 1
        elif ch == "}":
            if depth == 0:  # the enclosing block ends: keep its brace unless it is the error
                stray = i == pos and not text[start:i].strip()
                return start, i + 1 if stray else i
            depth -= 1
            if depth == 0 and i >= pos:
                return start, i + 1
        elif depth == 0 and i >= pos:
            return start, i + 1
    return start, len(text)


def _blank_regions(text: str, regions: list[tuple[int, int]]) -> str:
    """Blank every (start, end) region of ``text`` in one pass (regions sorted by start)."""
    if not regions:
        return text
    out: list[str] = []
    at = 0
    for lo, hi in regions:
        lo = max(lo, at)
        if hi <= lo:
            continue
        out.append(text[at:lo])
        out.append(_blank(text[lo:hi]))
        at = hi
    out.append(text[at:])
    return "".join(out)


def _drop_stray_statements(text: str, bad: list[int]) -> str:
    """One stray character costs one diagnostic: drop its whole statement.

    A stray character inside a statement already dropped adds nothing.
    """
    regions: list[tuple[int, int]] = []
    covered = -1
    for pos in bad:
        if pos < covered:
            continue
        lo, hi = _statement_around(text, pos)
        regions.append((lo, hi))
        covered = hi
    regions.sort()
    return _blank_regions(text, regions)


_FOR_DECL = re.compile(r"\bfor\s*\(\s*(int|real)\b")
_PARENS = re.compile(r"[()]")


def _reject_for_declarations(text: str, bag: DiagnosticBag, where: LineIndex) -> str:
    """``for (int i = 0; ...)`` would run its initializer only once, at load: refuse it clearly."""
    regions: list[tuple[int, int]] = []
    covered = -1
    for m in _FOR_DECL.finditer(text):
        if text.count('"', text.rfind("\n", 0, m.start()) + 1, m.start()) % 2:
            continue  # inside a quoted name (they never span lines)
        bag.error(
            "a declaration is not allowed in a for statement (variables are static and "
            "initialised once, at load); declare the variable before the loop",
            Span.at(*where.line_col(m.start(1)), len(m.group(1))),
        )
        if m.start() < covered:
            continue  # inside the header of an earlier one, already blanked
        depth, j = 0, len(text)
        for p in _PARENS.finditer(text, m.end(0) - len(m.group(1)) - 1):  # from the '('
            depth += 1 if p.group() == "(" else -1
            if depth == 0:
                j = p.start() + 1
                break
        regions.append((m.start(0), j))
        covered = j
    return _blank_regions(text, regions)


# Tokens that matter for finding where one top-level item ends and the next begins; a run
# of ';' (blanks between) is one token.
_STRUCTURE = re.compile(r'"[^"\n]*"|;(?:[ \t\r\n\f]*;)*|[{}()]|\bfor\b')
_ELSE_NEXT = re.compile(r"[ \t\r\n\f]*else\b")
_SEGMENT = 512  # characters of script per separate parse, at least


def _segments(text: str) -> tuple[str, list[int]]:
    """Drop redundant empty statements and find where the text may be parsed in pieces.

    A cut is made after a ';' that ends a top-level item (outside braces and parentheses, not
    followed by 'else'), so each piece parses on its own exactly as it does in the whole
    text: a syntax error costs a parse of its piece, not of the whole script.  A ';' that
    follows such a ';' is an empty statement with no effect, so a run of them is parsed as
    one (a run followed by 'else' keeps its last, so the error stays).
    """
    cuts = [0]
    drop: list[tuple[int, int]] = []
    braces = 0
    parens: list[list[int]] = []  # per open '(': [is a for header, ';' seen]
    after_for = False
    last_end = -1  # just after the last ';' that ended an item
    for m in _STRUCTURE.finditer(text):
        tok = m.group()
        if tok == "for":
            after_for = True
            continue
        if tok == "(":
            parens.append([after_for, 0])
        elif tok == ")":
            if parens:
                parens.pop()
        elif tok == "{":
            braces += 1
        elif tok == "}":
            braces = max(0, braces - 1)
        elif tok[0] == ";":
            i, j = m.span()  # the run's first ';' is at i, its last at j - 1
            while parens and i < j:  # inside parentheses: one ';' at a time
                top = parens[-1]
                top[1] += 1
                if top[0] and top[1] <= 2:  # a for header's ';'
                    i = text.find(";", i + 1, j)
                    i = j if i < 0 else i
                    continue
                parens.clear()  # an unclosed '(' ends with the statement (recovery does too)
            if i < j:
                else_next = _ELSE_NEXT.match(text, j) is not None
                lo = i + 1
                if last_end >= 0 and not text[last_end:i].strip() and (
                    j - i > 1 or not else_next
                ):
                    lo = i  # an empty statement after another item
                hi = j - 1 if else_next else j  # keep the ';' before an else
                if hi > lo:
                    drop.append((lo, hi))
                last_end = j
                if braces == 0 and not else_next and j - cuts[-1] >= _SEGMENT:
                    cuts.append(j)
        after_for = False
    if cuts[-1] != len(text):
        cuts.append(len(text))
    return _blank_regions(text, drop), cuts


def _describe(token: Token) -> str:
    if token.type == "$END":
        return "end of file"
    return repr(str(token))


def _expected(names: set[str]) -> str:
    if len(names & _EXPR_START) >= 4 and len(names - _EXPR_START - _CAST) <= 2:
        rest = sorted(_READABLE.get(t, t) for t in names - _EXPR_START - _CAST)
        return "an expression" + (" or " + " or ".join(rest) if rest else "")
    if len(names & _OPERATORS) >= 4:  # after an operand
        rest = sorted({_READABLE.get(t, f"'{t}'") for t in names - _OPERATORS})
        return "an operator" + (" or " + " or ".join(rest) if rest else "")
    shown = sorted({_READABLE.get(t, f"'{t}'") for t in names})
    if len(shown) > 6:
        return "a statement or declaration"
    return " or ".join(shown)


class _Recovery:
    """Report a syntax error, then blank out the statement it is in and parse again.

    Blanking keeps every later position unchanged, so diagnostics keep pointing at the file;
    parsing again from a clean state avoids the cascades that token skipping produces.
    """

    def __init__(self, bag: DiagnosticBag, text: str):
        self.bag = bag
        self.text = text  # comments already blanked

    def _line_col(self, offset: int) -> tuple[int, int]:
        line = self.text.count("\n", 0, offset) + 1
        return line, offset - (self.text.rfind("\n", 0, offset) + 1) + 1

    def _previous_end(self, pos: int) -> int | None:
        """Offset just after the last non-blank character before ``pos``."""
        j = min(pos, len(self.text))
        while j > 0:  # in chunks: blanked runs can be long
            lo = max(0, j - 4096)
            kept = self.text[lo:j].rstrip(" \t\r\n\f")
            if kept:
                return lo + len(kept)
            j = lo
        return None

    def report(self, e: UnexpectedInput) -> tuple[int, int] | None:
        """Record ``e``; return the (start, end) offsets to blank, or None to stop."""
        if isinstance(e, UnexpectedCharacters):  # the prescan should prevent these
            pos = e.pos_in_stream
            self.bag.error(f"unexpected character {e.char!r}", Span.at(e.line, e.column))
            return pos, pos + 1
        assert isinstance(e, UnexpectedToken)
        tok = e.token
        accepts = set(e.accepts or e.expected or ())
        at_end = tok.type == "$END"
        pos = len(self.text) if at_end or tok.start_pos is None else tok.start_pos
        prev = self._previous_end(pos)
        where = Span.at(*self._line_col(prev)) if prev is not None else Span.at(1, 1)
        # ';' ends the statement here (at a statement start it would be an empty statement)
        needs_semicolon = "SEMICOLON" in accepts and not accepts & _STMT_START
        if at_end:
            brace = self._unclosed_brace()
            if needs_semicolon and prev is not None:
                self.bag.error("expected ';' at end of file", where)
            elif "RBRACE" in accepts and brace is not None:
                self.bag.error(
                    "unexpected end of file; this '{' is not closed by '}'",
                    Span.at(*self._line_col(brace)),
                )
            elif "RBRACE" in accepts:
                self.bag.error("unexpected end of file; a '{' is not closed by '}'", where)
            else:
                self.bag.error(f"unexpected end of file; expected {_expected(accepts)}", where)
            return None
        keyword = self._keyword_before(pos)
        if keyword is not None and keyword[0] == "else":  # the lexer took a stray else for a name
            span = Span.at(*self._line_col(keyword[1]), 4)
            self.bag.error("'else' without a matching 'if'", span)
            return self._statement_around(pos)
        if tok.type == "ELSE":
            self.bag.error("'else' without a matching 'if'", _tspan(tok))
        elif tok.type == "RBRACE" and "RBRACE" not in accepts and not needs_semicolon:
            self.bag.error("unexpected '}' without a matching '{'", _tspan(tok))
        elif needs_semicolon and prev is not None and tok.line > self._line_col(prev)[0]:
            self.bag.error(f"expected ';' before {_describe(tok)}", where)
            # drop only the unfinished statement: the next one is checked too
            start = max(self.text.rfind(c, 0, prev) for c in ";{}") + 1
            if self.text[start:prev].strip():
                return start, prev
        else:
            self.bag.error(
                f"unexpected {_describe(tok)}; expected {_expected(accepts)}", _tspan(tok)
            )
        return self._statement_around(pos)

    def _unclosed_brace(self) -> int | None:
        """Offset of the innermost '{' left open at the end of the text, if any."""
        stack: list[int] = []
        quoted = False  # quoted names never span lines; unterminated ones are blanked
        for i, ch in enumerate(self.text):
            if ch == '"':
                quoted = not quoted
            elif quoted:
                continue
            elif ch == "{":
                stack.append(i)
            elif ch == "}" and stack:
                stack.pop()
        return stack[-1] if stack else None

    def _keyword_before(self, pos: int) -> tuple[str, int] | None:
        """A reserved word the lexer took for a name just before ``pos``, if any."""
        j = self._previous_end(pos)
        if j is None:
            return None
        k = j
        while k > 0 and (self.text[k - 1].isalnum() or self.text[k - 1] == "_"):
            k -= 1
        word = self.text[k:j]
        return (word, k) if word in KEYWORDS else None

    def _statement_around(self, pos: int) -> tuple[int, int]:
        return _statement_around(self.text, pos)


def _span(meta) -> Span:
    return Span(meta.line, meta.column, meta.end_line, meta.end_column)


def _tspan(tok: Token) -> Span:
    return Span(tok.line, tok.column, tok.end_line or tok.line, tok.end_column or tok.column + 1)


class _ToAst(Transformer):
    """lark tree -> vcontroller.calc.ast nodes."""

    def __init__(self, bag: DiagnosticBag):
        super().__init__(visit_tokens=False)
        self.bag = bag

    @v_args(meta=True)
    def start(self, meta, items):
        span = _span(meta) if not meta.empty else Span(1, 1, 1, 1)
        return ast.Program(span, [i for i in items if i is not None])

    def type(self, items):
        return str(items[0])

    @v_args(meta=True)
    def declaration(self, meta, items):
        return ast.Declaration(_span(meta), str(items[0]), items[1:])

    @v_args(meta=True)
    def declarator(self, meta, items):
        name, size, _assign, init = items
        if str(name) in KEYWORDS:
            self.bag.error(
                f"'{name}' is a reserved word and cannot be used as a name", _tspan(name)
            )
        return ast.Declarator(_span(meta), str(name), size, init)

    def array_size(self, items):
        return items[0]

    def init_list(self, items):
        return [i for i in items if i is not None]

    @v_args(meta=True)
    def empty(self, meta, items):
        return ast.Empty(_span(meta))

    @v_args(meta=True)
    def block(self, meta, items):
        return ast.Block(_span(meta), [i for i in items if i is not None])

    @v_args(meta=True)
    def assignment(self, meta, items):
        target, op, value = items
        return ast.Assign(_span(meta), target, str(op), _tspan(op), value)

    @v_args(meta=True)
    def call_stmt(self, meta, items):
        return ast.CallStmt(_span(meta), items[0])

    @v_args(meta=True)
    def if_stmt(self, meta, items):
        _kw, cond, then, _else, other = items
        return ast.If(_span(meta), cond, then, other)

    @v_args(meta=True)
    def while_stmt(self, meta, items):
        return ast.While(_span(meta), items[1], items[2])

    @v_args(meta=True)
    def for_stmt(self, meta, items):
        _kw, init, cond, step, body = items
        return ast.For(_span(meta), init, cond, step, body)

    @v_args(meta=True)
    def break_stmt(self, meta, items):
        return ast.Break(_span(meta))

    @v_args(meta=True)
    def continue_stmt(self, meta, items):
        return ast.Continue(_span(meta))

    # ----- expressions -----
    @v_args(meta=True)
    def name(self, meta, items):
        tok = items[0]
        if tok.type == "QNAME":
            text = str(tok)[1:-1]
            if not text:
                self.bag.error("empty quoted name", _tspan(tok))
            return ast.Name(_tspan(tok), text, True)
        if str(tok) in KEYWORDS:
            self.bag.error(f"'{tok}' is a reserved word and cannot be used as a name", _tspan(tok))
        return ast.Name(_tspan(tok), str(tok), False)

    @v_args(meta=True)
    def index(self, meta, items):
        return ast.Index(_span(meta), items[0], items[1])

    @v_args(meta=True)
    def int_lit(self, meta, items):
        text = str(items[0])
        value = int(text, 16) if text[:2] in ("0x", "0X") else int(text)
        span = _tspan(items[0])
        if text[:2] in ("0x", "0X"):
            if value > 0xFFFFFFFF:
                self.bag.error(f"hex constant {text} does not fit in a 32-bit int", span)
                value = 0
            elif value > 0x7FFFFFFF:
                value -= 1 << 32  # the two's-complement bit pattern, as C's int conversion
        elif value > 0x7FFFFFFF:
            self.bag.error(
                f"integer constant {text} is too large for int (max 2147483647); "
                f"write it as a real, e.g. {text}.0",
                span,
            )
            value = 0
        return ast.Num(span, value, True)

    @v_args(meta=True)
    def real_lit(self, meta, items):
        return ast.Num(_tspan(items[0]), float(str(items[0])), False)

    @v_args(meta=True)
    def call(self, meta, items):
        name, *args = items
        args = [a for a in args if a is not None]
        return ast.Call(_span(meta), str(name), _tspan(name), args)

    @v_args(meta=True)
    def cast(self, meta, items):
        return ast.Cast(_span(meta), str(items[0]), items[1])

    @v_args(meta=True)
    def unop(self, meta, items):
        return ast.Unary(_span(meta), str(items[0]), items[1])

    @v_args(meta=True)
    def binop(self, meta, items):
        left, op, right = items
        return ast.Binary(_span(meta), str(op), _tspan(op), left, right)

    @v_args(meta=True)
    def ternary(self, meta, items):
        return ast.Ternary(_span(meta), items[0], items[1], items[2])


def _parse_piece(text: str, lo: int, hi: int, where: LineIndex):
    """Parse ``text[lo:hi]`` as if in place: blank lines and columns before it keep lark's
    line and column numbers the file's."""
    line, col = where.line_col(lo)
    return "\n" * (line - 1) + " " * (col - 1) + text[lo:hi]


def parse(text: str, bag: DiagnosticBag, *, fast: bool = True) -> ast.Program | None:
    """Parse script text; syntax problems go into ``bag``. Returns None if nothing usable.

    The cost is linear in the size of the script whatever it holds: stray characters and
    declarations in for headers are blanked in one pass each, runs of empty statements
    collapse, and a syntax error re-parses only the piece of the script it is in.  A piece
    the direct parser (fast_parser) reads needs no lark parse at all; ``fast=False`` sends
    every piece through lark (the reference the direct parser is tested against).
    """
    where = LineIndex(text)
    clean, bad = _prescan(text, bag, where)
    clean = _drop_stray_statements(clean, bad)
    clean = _reject_for_declarations(clean, bag, where)
    clean, cuts = _segments(clean)
    trees: list = []  # per piece: a lark tree, or the items the fast parser built
    attempts = 0
    k = 0
    while k < len(cuts) - 1:
        lo, hi = cuts[k], cuts[k + 1]
        if fast:
            try:
                trees.append(fast_parser.parse_piece(clean, lo, hi, *where.line_col(lo)))
                k += 1
                continue
            except fast_parser.Fallback:
                pass
        piece = _parse_piece(clean, lo, hi, where)
        last = k + 2 == len(cuts)
        while True:
            try:
                trees.append(_lark().parse(piece))
                k += 1
                break
            except UnexpectedInput as exc:
                if (not last and isinstance(exc, UnexpectedToken)
                        and exc.token.type == "$END"):
                    # the piece ends inside an item after all: parse it with the next one
                    del cuts[k + 1]
                    clean = clean[:lo] + piece[len(piece) - (hi - lo):] + clean[hi:]
                    break
                attempts += 1
                if attempts > _MAX_SYNTAX_ERRORS:
                    return None
                region = _Recovery(bag, piece).report(exc)
                if region is None:
                    return None
                r_lo, r_hi = region
                blanked = _blank(piece[r_lo:r_hi])
                if blanked == piece[r_lo:r_hi]:  # no progress: give up rather than loop
                    return None
                piece = piece[:r_lo] + blanked + piece[r_hi:]
    items: list = []
    try:
        to_ast = _ToAst(bag)
        for tree in trees:
            items.extend(tree if isinstance(tree, list) else to_ast.transform(tree).body)
    except RecursionError:
        bag.error("the script is nested too deeply to compile", Span.at(1, 1))
        return None
    except VisitError as exc:  # a malformed recovered tree; the syntax errors already say why
        if isinstance(exc.orig_exc, RecursionError):
            bag.error("the script is nested too deeply to compile", Span.at(1, 1))
        elif not bag.has_errors():
            bag.error(f"cannot understand this script ({exc.orig_exc})", Span.at(1, 1))
        return None
    if items:
        first, end = items[0].span, items[-1].span
        span = Span(first.line, first.col, end.end_line, end.end_col)
    else:
        span = Span(1, 1, 1, 1)
    return ast.Program(span, items)
