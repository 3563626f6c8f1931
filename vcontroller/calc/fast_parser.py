"""A direct parser for valid pieces of script, so ordinary scripts skip lark's parse tree.

lark's LALR parser builds a parse tree (a reduction per precedence level for every operand,
positions propagated at each) that is then transformed into our syntax tree; for a 100 KB
script that is seconds.  This parser reads the same grammar (grammar.lark) by recursive
descent with precedence climbing and builds the syntax tree directly, with the spans lark's
position propagation gives (an inlined child such as ``(expr)`` or ``assignment ";"`` lends
its parent the outer extent, the node keeps its own).

It only ever accepts what the grammar accepts: anything it is not sure of (a syntax error, a
reserved word used as a name, a constant that needs a diagnostic, deep nesting) makes it
give up with :class:`Fallback`, and the piece goes through lark, which reports exactly what
it always did.  So it never produces a diagnostic of its own.
"""

from __future__ import annotations

import re

from vcontroller.calc import ast
from vcontroller.calc.diagnostics import Span

__all__ = ["MAX_DEPTH", "Fallback", "parse_piece"]

# Deeper than this (syntax-tree levels) goes through lark, whose tree transform reports a
# script nested too deeply to compile; far below where that happens, far above real code.
MAX_DEPTH = 100

_KEYWORDS = {
    "real": "REAL_KW", "int": "INT_KW", "if": "IF", "else": "ELSE", "while": "WHILE",
    "for": "FOR", "break": "BREAK", "continue": "CONTINUE",
}
_OPS = {
    "+=": "PLUSEQ", "-=": "MINUSEQ", "*=": "STAREQ", "/=": "SLASHEQ", "||": "OROR",
    "&&": "ANDAND", "==": "EQ", "!=": "NE", "<=": "LE", ">=": "GE", "<<": "SHL", ">>": "SHR",
    "|": "BAR", "^": "CARET", "&": "AMP", "<": "LT", ">": "GT", "+": "PLUS", "-": "MINUS",
    "*": "STAR", "/": "SLASH", "%": "PERCENT", "!": "BANG", "~": "TILDE", "=": "ASSIGN",
    ";": "SEMICOLON", ",": "COMMA", "(": "LPAR", ")": "RPAR", "[": "LSQB", "]": "RSQB",
    "{": "LBRACE", "}": "RBRACE", "?": "QMARK", ":": "COLON",
}
# The terminals of grammar.lark in lark's lexer order (priority, then longest first), so a
# token taken here is the token lark's contextual lexer takes wherever the grammar allows it;
# each match takes the blanks before its token (possessively: no backtracking over a run).
# A comment cannot remain (the prescan blanks them); one would mean we are unsure: give up.
_TOKEN = re.compile(
    r"([ \t\f\r\n]*+)(?:"
    r"(?P<REAL>([0-9]+\.[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?|[0-9]+[eE][+-]?[0-9]+)"
    r"|(?P<INT>0[xX][0-9a-fA-F]+|[0-9]+)"
    r"|(?P<NAME>[A-Za-z_][A-Za-z0-9_]*)"
    r'|(?P<QNAME>"[^"\n]*")'
    r"|(?P<bad>//|/\*)"
    r"|(?P<OP>\+=|-=|\*=|/=|\|\||&&|==|!=|<=|>=|<<|>>|[|^&<>+\-*/%!~=;,()\[\]{}?:]))"
)
# Binary operators and their precedence (grammar.lark, lowest first); all left-associative.
_PREC = {
    "OROR": 1, "ANDAND": 2, "BAR": 3, "CARET": 4, "AMP": 5, "EQ": 6, "NE": 6,
    "LT": 7, "GT": 7, "LE": 7, "GE": 7, "SHL": 8, "SHR": 8, "PLUS": 9, "MINUS": 9,
    "STAR": 10, "SLASH": 10, "PERCENT": 10,
}
_UNARY = {"BANG", "TILDE", "PLUS", "MINUS"}
_ASSIGN_OPS = {"ASSIGN", "PLUSEQ", "MINUSEQ", "STAREQ", "SLASHEQ"}
_END = ("$END", "", 0, 0, 0)


class Fallback(Exception):
    """This piece needs lark (an error, a diagnostic to make, or we are unsure)."""


def _tokens(text: str, lo: int, hi: int, line: int, col: int) -> list[tuple]:
    """(type, text, line, column, end column) of every token of ``text[lo:hi]``; the piece
    starts at ``line``, ``col`` of the file."""
    out: list[tuple] = []
    append = out.append
    line_start = lo - (col - 1)  # offset where the current line starts
    pos = lo
    keywords, ops = _KEYWORDS, _OPS
    match = _TOKEN.match  # not finditer: after the last token it would search the blanks
    while (m := match(text, pos, hi)) is not None:  # from every position: quadratic
        start, end = m.span()
        tstart = m.end(1)
        if tstart != start:
            nl = text.rfind("\n", start, tstart)
            if nl >= 0:
                line += text.count("\n", start, tstart)
                line_start = nl + 1
        kind = m.lastgroup
        value = m.group(kind)
        if kind == "OP":
            kind = ops[value]
        elif kind == "NAME":
            kind = keywords.get(value, "NAME")
        elif kind == "bad":
            raise Fallback
        c = tstart - line_start + 1
        append((kind, value, line, c, c + end - tstart))
        pos = end
    if text[pos:hi].strip(" \t\f\r\n"):  # something no token matches
        raise Fallback
    append(_END)
    return out


def _tspan(tok: tuple) -> Span:
    return Span(tok[2], tok[3], tok[2], tok[4])


class _Parser:
    """Recursive descent over grammar.lark.  Expressions come back as
    (node, line, col, end_line, end_col, depth): the extent lark's positions give a parent."""

    __slots__ = ("i", "toks")

    def __init__(self, toks: list[tuple]):
        self.toks = toks
        self.i = 0

    def expect(self, kind: str) -> tuple:
        tok = self.toks[self.i]
        if tok[0] != kind:
            raise Fallback
        self.i += 1
        return tok

    # ----- items and statements: (node, line, col, end_line, end_col, depth) -----
    def item(self) -> tuple:
        if self.toks[self.i][0] in ("REAL_KW", "INT_KW"):
            return self.declaration()
        return self.statement()

    def declaration(self) -> tuple:
        ttok = self.toks[self.i]
        self.i += 1
        decls = [self.declarator()]
        depth = decls[0][5]
        while self.toks[self.i][0] == "COMMA":
            self.i += 1
            d = self.declarator()
            decls.append(d)
            depth = max(depth, d[5])
        semi = self.expect("SEMICOLON")
        node = ast.Declaration(Span(ttok[2], ttok[3], semi[2], semi[4]), ttok[1],
                               [d[0] for d in decls])
        return node, ttok[2], ttok[3], semi[2], semi[4], depth + 1

    def declarator(self) -> tuple:
        name = self.expect("NAME")
        el, ec = name[2], name[4]
        size = init = None
        depth = 0
        toks = self.toks
        if toks[self.i][0] == "LSQB":
            self.i += 1
            e = self.expr()
            close = self.expect("RSQB")
            size, depth, el, ec = e[0], e[5], close[2], close[4]
        if toks[self.i][0] == "ASSIGN":
            self.i += 1
            if toks[self.i][0] == "LBRACE":
                open_ = toks[self.i]
                self.i += 1
                items = [self.expr()]
                while toks[self.i][0] == "COMMA":
                    self.i += 1
                    if toks[self.i][0] == "RBRACE":  # the optional trailing ','
                        break
                    items.append(self.expr())
                close = self.expect("RBRACE")
                init = [e[0] for e in items]
                depth = max(depth, 1 + max(e[5] for e in items))
                el, ec = close[2], close[4]
                del open_
            else:
                e = self.expr()
                init, el, ec = e[0], e[3], e[4]
                depth = max(depth, e[5])
        node = ast.Declarator(Span(name[2], name[3], el, ec), name[1], size, init)
        return node, name[2], name[3], el, ec, depth + 1

    def statement(self) -> tuple:
        toks = self.toks
        tok = toks[self.i]
        kind = tok[0]
        if kind == "NAME" or kind == "QNAME":
            if kind == "NAME" and toks[self.i + 1][0] == "LPAR":
                c = self.call()
                semi = self.expect("SEMICOLON")
                span = Span(c[1], c[2], semi[2], semi[4])
                return ast.CallStmt(span, c[0]), c[1], c[2], semi[2], semi[4], c[5] + 1
            a = self.assignment()
            semi = self.expect("SEMICOLON")
            return a[0], a[1], a[2], semi[2], semi[4], a[5]  # ';' is the container's
        if kind == "SEMICOLON":
            self.i += 1
            return ast.Empty(_tspan(tok)), tok[2], tok[3], tok[2], tok[4], 1
        if kind == "LBRACE":
            self.i += 1
            body = []
            depth = 0
            while toks[self.i][0] != "RBRACE":
                if toks[self.i][0] == "$END":
                    raise Fallback
                s = self.item()
                body.append(s[0])
                depth = max(depth, s[5])
            close = toks[self.i]
            self.i += 1
            span = Span(tok[2], tok[3], close[2], close[4])
            return ast.Block(span, body), tok[2], tok[3], close[2], close[4], depth + 1
        if kind == "IF":
            self.i += 1
            self.expect("LPAR")
            cond = self.expr()
            self.expect("RPAR")
            then = self.statement()
            last, other = then, None
            if toks[self.i][0] == "ELSE":  # the nearest 'if' takes it (lark shifts)
                self.i += 1
                last = self.statement()
                other = last[0]
            depth = 1 + max(cond[5], then[5], last[5])
            span = Span(tok[2], tok[3], last[3], last[4])
            return ast.If(span, cond[0], then[0], other), tok[2], tok[3], last[3], last[4], depth
        if kind == "WHILE":
            self.i += 1
            self.expect("LPAR")
            cond = self.expr()
            self.expect("RPAR")
            body = self.statement()
            span = Span(tok[2], tok[3], body[3], body[4])
            depth = 1 + max(cond[5], body[5])
            return ast.While(span, cond[0], body[0]), tok[2], tok[3], body[3], body[4], depth
        if kind == "FOR":
            self.i += 1
            self.expect("LPAR")
            parts: list = []
            depth = 0
            for follow in ("SEMICOLON", "SEMICOLON", "RPAR"):
                if toks[self.i][0] == follow:
                    parts.append(None)
                else:
                    p = self.expr() if follow == "SEMICOLON" and len(parts) == 1 else (
                        self.assignment())
                    parts.append(p[0])
                    depth = max(depth, p[5])
                self.expect(follow)
            body = self.statement()
            span = Span(tok[2], tok[3], body[3], body[4])
            depth = 1 + max(depth, body[5])
            node = ast.For(span, parts[0], parts[1], parts[2], body[0])
            return node, tok[2], tok[3], body[3], body[4], depth
        if kind == "BREAK" or kind == "CONTINUE":
            self.i += 1
            semi = self.expect("SEMICOLON")
            span = Span(tok[2], tok[3], semi[2], semi[4])
            node = ast.Break(span) if kind == "BREAK" else ast.Continue(span)
            return node, tok[2], tok[3], semi[2], semi[4], 1
        raise Fallback

    def assignment(self) -> tuple:
        target = self.lvalue()
        op = self.toks[self.i]
        if op[0] not in _ASSIGN_OPS:
            raise Fallback
        self.i += 1
        value = self.expr()
        span = Span(target[1], target[2], value[3], value[4])
        depth = 1 + max(target[5], value[5])
        node = ast.Assign(span, target[0], op[1], _tspan(op), value[0])
        return node, target[1], target[2], value[3], value[4], depth

    def lvalue(self) -> tuple:
        n = self.name()
        if self.toks[self.i][0] == "LSQB":
            return self.index(n)
        return n

    # ----- expressions -----
    def name(self) -> tuple:
        tok = self.toks[self.i]
        if tok[0] == "NAME":
            node = ast.Name(_tspan(tok), tok[1], False)
        elif tok[0] == "QNAME" and len(tok[1]) > 2:  # an empty one needs a diagnostic
            node = ast.Name(_tspan(tok), tok[1][1:-1], True)
        else:
            raise Fallback
        self.i += 1
        return node, tok[2], tok[3], tok[2], tok[4], 1

    def index(self, n: tuple) -> tuple:
        self.i += 1  # '['
        e = self.expr()
        close = self.expect("RSQB")
        span = Span(n[1], n[2], close[2], close[4])
        return (ast.Index(span, n[0], e[0]), n[1], n[2], close[2], close[4],
                1 + max(n[5], e[5]))

    def expr(self) -> tuple:
        cond = self.binary(1)
        if self.toks[self.i][0] != "QMARK":
            return cond
        self.i += 1
        then = self.expr()
        self.expect("COLON")
        other = self.expr()  # the else part is a ternary: the same as an expr here
        span = Span(cond[1], cond[2], other[3], other[4])
        depth = 1 + max(cond[5], then[5], other[5])
        if depth > MAX_DEPTH:
            raise Fallback
        return (ast.Ternary(span, cond[0], then[0], other[0]), cond[1], cond[2], other[3],
                other[4], depth)

    def binary(self, min_prec: int) -> tuple:
        left = self.unary()
        toks = self.toks
        prec_of = _PREC.get
        while True:
            op = toks[self.i]
            prec = prec_of(op[0])
            if prec is None or prec < min_prec:
                return left
            self.i += 1
            right = self.binary(prec + 1)
            depth = 1 + max(left[5], right[5])
            if depth > MAX_DEPTH:
                raise Fallback
            span = Span(left[1], left[2], right[3], right[4])
            left = (ast.Binary(span, op[1], _tspan(op), left[0], right[0]), left[1], left[2],
                    right[3], right[4], depth)

    def unary(self) -> tuple:
        tok = self.toks[self.i]
        kind = tok[0]
        if kind in _UNARY:
            self.i += 1
            operand = self.unary()
            depth = operand[5] + 1
            if depth > MAX_DEPTH:
                raise Fallback
            span = Span(tok[2], tok[3], operand[3], operand[4])
            return (ast.Unary(span, tok[1], operand[0]), tok[2], tok[3], operand[3],
                    operand[4], depth)
        if kind == "REAL":
            self.i += 1
            return ast.Num(_tspan(tok), float(tok[1]), False), tok[2], tok[3], tok[2], tok[4], 1
        if kind == "INT":
            self.i += 1
            text = tok[1]
            if text[:2] in ("0x", "0X"):
                value = int(text, 16)
                if value > 0xFFFFFFFF:
                    raise Fallback  # a diagnostic
                if value > 0x7FFFFFFF:
                    value -= 1 << 32  # the two's-complement bit pattern, as C's int conversion
            else:
                value = int(text)
                if value > 0x7FFFFFFF:
                    raise Fallback  # a diagnostic
            return ast.Num(_tspan(tok), value, True), tok[2], tok[3], tok[2], tok[4], 1
        if kind == "NAME" and self.toks[self.i + 1][0] == "LPAR":
            return self.call()
        if kind == "NAME" or kind == "QNAME":
            n = self.name()
            if self.toks[self.i][0] == "LSQB":
                return self.index(n)
            return n
        if kind == "LPAR":
            self.i += 1
            inner = self.expr()
            close = self.expect("RPAR")
            # inlined: the node keeps its span, its parent sees the parentheses
            return inner[0], tok[2], tok[3], close[2], close[4], inner[5]
        if kind == "REAL_KW" or kind == "INT_KW":
            self.i += 1
            self.expect("LPAR")
            operand = self.expr()
            close = self.expect("RPAR")
            span = Span(tok[2], tok[3], close[2], close[4])
            return (ast.Cast(span, tok[1], operand[0]), tok[2], tok[3], close[2], close[4],
                    operand[5] + 1)
        raise Fallback

    def call(self) -> tuple:
        name = self.toks[self.i]
        self.i += 2  # NAME '('
        args = []
        depth = 0
        toks = self.toks
        if toks[self.i][0] != "RPAR":
            while True:
                a = self.expr()
                args.append(a[0])
                depth = max(depth, a[5])
                if toks[self.i][0] != "COMMA":
                    break
                self.i += 1
        close = self.expect("RPAR")
        span = Span(name[2], name[3], close[2], close[4])
        node = ast.Call(span, name[1], _tspan(name), args)
        return node, name[2], name[3], close[2], close[4], depth + 1


def parse_piece(text: str, lo: int, hi: int, line: int, col: int) -> list[ast.Stmt]:
    """The items of ``text[lo:hi]`` (which starts at ``line``, ``col``), or :class:`Fallback`."""
    toks = _tokens(text, lo, hi, line, col)
    p = _Parser(toks)
    items = []
    try:
        while toks[p.i][0] != "$END":
            s = p.item()
            if s[5] > MAX_DEPTH:
                raise Fallback
            items.append(s[0])
    except RecursionError:
        raise Fallback from None
    return items
