"""Compiled station tick: the generated tick function in C (docs/running.md, "Compiled tick").

The tick function codegen.py emits uses a small, regular subset of Python.  ``translate`` reads
its syntax tree (``ast``: comments never reach the C text, only validated identifiers and
literal values do) and writes one C function that runs the same ticks on its own copy of the
state.  A tick that would take a path the translation does not cover (a calculation fault, an
event, a noise block refill, a math function Python would raise in) is "deoptimised": the C
function returns at the start of that tick with its state as it was, and the wrapper runs that
one tick with the Python function, so both engines give the same state, rows and events.

The C text is compiled with the system C compiler under flags that keep IEEE semantics (no
fast-math, no contraction into fused multiply-adds, no builtins folding libm calls at compile
time), so every libm call is the one Python's math module makes.  Built libraries are cached
in ``$XDG_CACHE_HOME/vcontroller/ticks`` keyed by the hash of the C text, compiler and flags.
"""

from __future__ import annotations

import ast
import ctypes
import functools
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = [
    "DEFAULT_TICK",
    "ENV_TICK",
    "TICK_MODES",
    "CompiledTick",
    "TickBuildError",
    "build_compiled_tick",
    "cache_dir",
    "select_tick",
    "translate",
]

TICK_MODES = ("auto", "compiled", "python")
DEFAULT_TICK = "python"  # the station key's default ([station] tick): compiling is asked for
# (a station variant compiles in 1-5 s, a 6-DOF one in about 40 s: too long for every --set)
ENV_TICK = "VCONTROLLER_TICK"  # overrides the station key (tests, benchmarks)
CFLAGS = ("-O2", "-fno-fast-math", "-ffp-contract=off", "-fno-builtin", "-fno-strict-aliasing",
          "-fPIC", "-shared")

LARGE_SOURCE = 400_000  # characters of C
_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_F, _I, _B = "f", "i", "b"  # C double, int64_t, int (a Python float, int, bool)
_CTYPE = {_F: "double", _I: "int64_t", _B: "int"}
_NEVER = "never"  # the type of an expression that always deoptimises
_INT_MAX = (1 << 62)  # integer literals beyond this are left to Python

# math-module functions of one argument: CPython raises where the result is NaN from a number
# or infinite from a finite number (and on errno for large finite results); those ticks deopt.
_MATH1 = {"_sqrt": "sqrt", "_exp": "exp", "_log": "log", "_log10": "log10", "_sin": "sin",
          "_cos": "cos", "_tan": "tan", "_asin": "asin", "_acos": "acos", "_atan": "atan",
          "_tanh": "tanh", "_fabs": "fabs"}
# C99 functions that Python's helpers reproduce exactly (calc/runtime.py): never deopt
_CMATH1 = {"_c_exp": "exp", "_c_sinh": "sinh", "_c_cosh": "cosh", "_c_log": "vc_c_log",
           "_c_log10": "vc_c_log10", "_c_floor": "vc_c_floor", "_c_ceil": "vc_c_ceil"}

_HEADER = r"""
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <errno.h>
#include <math.h>
#include <stdint.h>
#include <string.h>
static double vc_c_log(double x)
{ return x > 0.0 ? log(x) : (x == 0.0 ? -HUGE_VAL : __builtin_nan("")); }
static double vc_c_log10(double x)
{ return x > 0.0 ? log10(x) : (x == 0.0 ? -HUGE_VAL : __builtin_nan("")); }
static double vc_c_floor(double x) { return x - x == 0.0 ? copysign(floor(x), x) : x; }
static double vc_c_ceil(double x) { return x - x == 0.0 ? copysign(ceil(x), x) : x; }
static double vc_div0(double a, double b) {
    if (a != a || a == 0.0) return __builtin_nan("");
    return copysign(HUGE_VAL, a) * copysign(1.0, b);
}
static double vc_quantize(double x, double lsb, int *bad) {
    if (lsb == 0.0 || lsb - lsb != 0.0 || x - x != 0.0) return x;
    double q = x / lsb;
    if (q - q != 0.0) return x;
    if (!(fabs(q) < 4.0e18)) { *bad = 1; return 0.0; }
    return nearbyint(q) * lsb;
}
static int vc_math_bad(double a, double r) {
    if (r != r) return a == a;
    if (r - r != 0.0) return a - a == 0.0;
    return errno != 0 && !(errno == ERANGE && fabs(r) < 1.5);
}
static int64_t vc_wrap32(int64_t v) { return (int64_t)(int32_t)(uint32_t)(uint64_t)v; }
"""


# The extension module around vc_call: vc_run(ctx, python_fn, *the tick's arguments) runs the
# ticks and the deoptimised ones through python_fn; vc_release frees a context's arrays.
_MODULE = r"""
static PyObject *vc_pycall(PyObject *fn, PyObject *S, int64_t k, int64_t n, PyObject *REC,
                           int64_t roff, PyObject *every, PyObject *pack, PyObject *ev)
{
    PyObject *a[8];
    a[0] = S; a[1] = PyLong_FromLongLong(k); a[2] = PyLong_FromLongLong(n); a[3] = REC;
    a[4] = PyLong_FromLongLong(roff); a[5] = every; a[6] = pack; a[7] = ev;
    PyObject *r = NULL;
    if (a[1] && a[2] && a[4]) r = PyObject_Vectorcall(fn, a, 8, NULL);
    Py_XDECREF(a[1]); Py_XDECREF(a[2]); Py_XDECREF(a[4]);
    return r;
}

static PyObject *vc_run(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 10) { PyErr_SetString(PyExc_TypeError, "vc_run takes 10 arguments"); return NULL; }
    int64_t *ctx = (int64_t *)PyLong_AsVoidPtr(args[0]);
    PyObject *fn = args[1], *S = args[2], *REC = args[5], *pack = args[8], *ev = args[9];
    int64_t k = PyLong_AsLongLong(args[3]), n = PyLong_AsLongLong(args[4]);
    int64_t roff = PyLong_AsLongLong(args[6]), every = PyLong_AsLongLong(args[7]);
    if (PyErr_Occurred()) return NULL;
    char *rec = NULL; int64_t rec_len = 0;
    if (REC != Py_None) {
        if (!PyByteArray_CheckExact(REC)) {
            ctx[7]++;
            return vc_pycall(fn, S, k, n, REC, roff, args[7], pack, ev);
        }
        rec = PyByteArray_AS_STRING(REC); rec_len = PyByteArray_GET_SIZE(REC);
    }
    if (!PyList_CheckExact(ev) || every < 1) {
        ctx[7]++;
        return vc_pycall(fn, S, k, n, REC, roff, args[7], pack, ev);
    }
    int64_t end = k + n, out[2];
    for (;;) {
        int64_t rc = vc_call(S, ctx, rec, rec_len, k, end - k, roff, every, out);
        if (rc == 0) return Py_BuildValue("(LL)", (long long)out[0], (long long)out[1]);
        if (rc == 2) {
            ctx[7]++;
            return vc_pycall(fn, S, k, end - k, REC, roff, args[7], pack, ev);
        }
        if (rc != 1) return NULL;
        ctx[6]++;  /* the C code stopped at the start of tick out[0]: Python runs it */
        PyObject *r = vc_pycall(fn, S, out[0], 1, REC, out[1], args[7], pack, ev);
        if (!r) return NULL;
        if (!PyTuple_CheckExact(r) || PyTuple_GET_SIZE(r) != 2) return r;
        k = PyLong_AsLongLong(PyTuple_GET_ITEM(r, 0));
        roff = PyLong_AsLongLong(PyTuple_GET_ITEM(r, 1));
        if (PyErr_Occurred()) { Py_DECREF(r); return NULL; }
        if (PyList_GET_SIZE(ev) > 0 || k >= end) return r;
        Py_DECREF(r);
    }
}

static PyObject *vc_release(PyObject *self, PyObject *arg)
{
    int64_t *ctx = (int64_t *)PyLong_AsVoidPtr(arg);
    if (!ctx) return NULL;
    void **ap = (void **)ctx[1]; char **bk = (char **)ctx[4];
    PyObject **acache = (PyObject **)ctx[5];
    int64_t *acap = (int64_t *)ctx[3];
    for (int j = 0; j < NARRAYS; j++) {
        PyMem_Free(ap[j]); ap[j] = NULL; PyMem_Free(bk[j]); bk[j] = NULL; acap[j] = 0;
        Py_CLEAR(acache[j]);
    }
    Py_RETURN_NONE;
}

static PyMethodDef vc_methods[] = {
    {"vc_run", (PyCFunction)(void (*)(void))vc_run, METH_FASTCALL, "run ticks"},
    {"vc_release", vc_release, METH_O, "free a context"},
    {NULL, NULL, 0, NULL}
};
static struct PyModuleDef vc_module = {PyModuleDef_HEAD_INIT, "MODNAME", NULL, -1, vc_methods};
PyMODINIT_FUNC PyInit_MODNAME(void) { return PyModule_Create(&vc_module); }
"""


class TickBuildError(Exception):
    """The tick cannot be compiled (translation, compiler or loading); the message says why."""


class _Unsupported(TickBuildError):
    pass


def _hexf(v: float) -> str:
    if v != v:
        return '__builtin_nan("")'
    if v in (float("inf"), float("-inf")):
        return "HUGE_VAL" if v > 0 else "(-HUGE_VAL)"
    return f"({v.hex()})"


def _kind(value: Any) -> str:
    if isinstance(value, bool):
        return _B
    if isinstance(value, int):
        return _I
    if isinstance(value, float):
        return _F
    if isinstance(value, (list, tuple)):
        return "seq"
    return "obj"


def _elem_kind(value: list | tuple) -> str:
    kinds = {_kind(x) for x in value}
    if not kinds or kinds == {_F}:
        return _F
    if kinds == {_I}:
        return _I
    raise _Unsupported(f"an array of mixed or non-numeric values ({sorted(kinds)})")


class TickPlan:
    """What the wrapper needs: slot kinds, the slots the tick rebinds, the arrays."""

    def __init__(self) -> None:
        self.csource = ""
        self.nslots = 0
        self.kinds: list[str] = []  # per slot: f, i, b, seq, obj
        self.rebound: list[int] = []  # slots the tick stores back (scalars)
        self.arrays: list[int] = []  # slots of arrays the tick reads, in array-table order
        self.array_elem: list[str] = []
        self.mutated: set[int] = set()  # array slots the tick writes into
        self.refilled: set[int] = set()  # array slots only ever replaced (noise blocks)


class _Translator:
    """The restricted Python of codegen.py's ``_run`` -> one C function (see module doc)."""

    def __init__(self, source: str, initial: list[Any]):
        self.source = source
        self.initial = initial
        self.plan = TickPlan()
        self.slot_of: dict[str, int] = {}
        self.types: dict[str, str] = {}  # C locals (slot scalars, temps, params)
        self.arrays: dict[str, int] = {}  # name -> array table index
        self.helpers: dict[str, str] = {}  # local alias -> helper name
        self.objects: set[str] = set()  # names only deopting paths may use
        self.out: list[str] = []
        self.ntmp = 0
        self.assigned_slots: set[str] = set()

    # ----- structure of _run
    def run(self) -> TickPlan:
        try:
            mod = ast.parse(self.source)
        except SyntaxError as exc:
            raise _Unsupported(f"tick source does not parse: {exc}") from None
        if len(mod.body) != 1 or not isinstance(mod.body[0], ast.FunctionDef):
            raise _Unsupported("tick source is not one function")
        fn = mod.body[0]
        args = [a.arg for a in fn.args.args]
        if args != ["_S", "_k0", "_n", "_REC", "_roff", "_every", "_pack", "_ev"]:
            raise _Unsupported(f"unexpected tick arguments {args}")
        loop = None
        rebound: list[tuple[str, int]] = []
        nslots = len(self.initial)
        for st in fn.body:
            if (isinstance(st, ast.Assign) and len(st.targets) == 1
                    and isinstance(st.targets[0], ast.Name) and isinstance(st.value, ast.Name)):
                t, v = st.targets[0].id, st.value.id
                if v.startswith("_H_") and t == v[2:]:
                    self.helpers[t] = t
                    continue
                if (t, v) == ("_k", "_k0"):
                    continue
                raise _Unsupported(f"unexpected statement: {t} = {v}")
            if (isinstance(st, ast.Assign) and len(st.targets) == 1
                    and isinstance(st.targets[0], ast.Tuple)):
                lo, hi = self._slice_of_S(st.value)
                names = [self._ident(e) for e in st.targets[0].elts]
                if len(names) != hi - lo:
                    raise _Unsupported("state unpacking does not match its slice")
                for j, name in enumerate(names):
                    self.slot_of[name] = lo + j
                continue
            if isinstance(st, ast.For):
                loop = st
                continue
            if (isinstance(st, ast.Assign) and len(st.targets) == 1
                    and isinstance(st.targets[0], ast.Subscript)):
                tgt = st.targets[0]
                if (isinstance(tgt.value, ast.Name) and tgt.value.id == "_S"
                        and isinstance(tgt.slice, ast.Constant) and isinstance(st.value, ast.Name)):
                    rebound.append((self._ident(st.value), int(tgt.slice.value)))
                    continue
            if isinstance(st, ast.Return):
                continue
            raise _Unsupported(f"unexpected statement at line {st.lineno}")
        if loop is None:
            raise _Unsupported("no tick loop")
        if sorted(self.slot_of.values()) != list(range(nslots)):
            raise _Unsupported("state slots do not match the state layout")
        kinds = [_kind(v) for v in self.initial]
        self.plan.nslots = nslots
        self.plan.kinds = kinds
        for name, i in self.slot_of.items():
            k = kinds[i]
            if k in (_F, _I, _B):
                self.types[name] = k
            elif k == "seq":
                self.arrays[name] = len(self.plan.arrays)
                self.plan.arrays.append(i)
                self.plan.array_elem.append(_elem_kind(self.initial[i]))
            else:
                self.objects.add(name)
        for name, i in rebound:
            if self.slot_of.get(name) != i:
                raise _Unsupported(f"store of {name} into the wrong slot")
        self.types.update({"_k": _I, "_roff": _I, "_every": _I, "_k0": _I, "_n": _I})
        self._main_loop(loop)
        # arrays: rebinding happens only on deopting paths (noise blocks); none may be stored
        # back as scalars.  Scalars stored back: exactly codegen's list.
        rebound_scalars = []
        for name, i in rebound:
            if name in self.arrays:
                self.plan.refilled.add(i)
            elif name in self.types:
                rebound_scalars.append(i)
            else:
                raise _Unsupported(f"store of {name}, not a number or array")
        missing = sorted(n for n in self.assigned_slots if self.slot_of[n] not in rebound_scalars)
        if missing:
            raise _Unsupported(f"the tick assigns {missing[:3]} but does not store them")
        self.plan.rebound = sorted(rebound_scalars)
        self.plan.csource = self._function()
        return self.plan

    def _slice_of_S(self, node: ast.AST) -> tuple[int, int]:
        if (isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name)
                and node.value.id == "_S" and isinstance(node.slice, ast.Slice)
                and isinstance(node.slice.lower, ast.Constant)
                and isinstance(node.slice.upper, ast.Constant) and node.slice.step is None):
            return int(node.slice.lower.value), int(node.slice.upper.value)
        raise _Unsupported("state unpacking from something other than a slice of _S")

    def _ident(self, node: ast.AST) -> str:
        if not isinstance(node, ast.Name) or not _IDENT.match(node.id):
            raise _Unsupported("a target that is not a plain name")
        return node.id

    def _main_loop(self, loop: ast.For) -> None:
        it = loop.iter
        ok = (isinstance(loop.target, ast.Name) and loop.target.id == "_k"
              and isinstance(it, ast.Call) and isinstance(it.func, ast.Name)
              and it.func.id == "range" and len(it.args) == 2)
        if not ok:
            raise _Unsupported("the tick loop is not `for _k in range(_k0, _k0 + _n)`")
        self.body_lines: list[str] = []
        self.out = self.body_lines
        self._block(loop.body, 2)

    # ----- statements
    def emit(self, indent: int, text: str) -> None:
        self.out.append("    " * indent + text)

    def _block(self, body: list[ast.stmt], ind: int) -> None:
        for st in body:
            if self._deopts(st):
                self.emit(ind, "goto deopt;")
                return  # the rest of the block is never reached in C
            self._stmt(st, ind)

    def _deopts(self, st: ast.stmt) -> bool:
        """Statements only the Python tick runs: raise, events, noise refills."""
        if isinstance(st, ast.Raise):
            return True
        value = st.value if isinstance(st, (ast.Expr, ast.Assign)) else None
        if isinstance(value, ast.Call) and isinstance(value.func, ast.Attribute):
            f = value.func
            if isinstance(f.value, ast.Name) and (
                    (f.value.id == "_ev" and f.attr == "append")
                    or (f.value.id not in self.types and f.attr == "block")):
                return True
        return False

    def _const_test(self, node: ast.AST) -> bool | None:
        if isinstance(node, ast.Constant) and isinstance(node.value, (bool, int)):
            return bool(node.value)
        if isinstance(node, ast.Name) and node.id == "_ev":
            return False  # every event deopts: in C the list is always empty
        return None

    def _stmt(self, st: ast.stmt, ind: int) -> None:
        if isinstance(st, ast.Assign):
            if len(st.targets) == 1:
                self._assign(st.targets[0], st.value, ind)
                return
            code, ty = self.expr(st.value)
            t = self.tmp()
            self.emit(ind, f"{_CTYPE[self._concrete(ty)]} {t} = {code};")
            for tgt in st.targets:
                self._assign_code(tgt, t, self._concrete(ty), ind)
        elif isinstance(st, ast.AugAssign):
            if not isinstance(st.target, ast.Name):
                raise _Unsupported("augmented assignment to something other than a name")
            name = st.target.id
            left = (self._name_load(name), self._var_type(name))
            code, ty = self._binop(st.op, left, self.expr(st.value))
            self._store_name(name, code, ty, ind)
        elif isinstance(st, ast.If):
            c = self._const_test(st.test)
            if c is True:
                self._block(st.body, ind)
            elif c is False:
                self._block(st.orelse, ind)
            else:
                self.emit(ind, f"if ({self.truth(st.test)}) {{")
                self._block(st.body, ind + 1)
                if st.orelse:
                    self.emit(ind, "} else {")
                    self._block(st.orelse, ind + 1)
                self.emit(ind, "}")
        elif isinstance(st, ast.While):
            if st.orelse:
                raise _Unsupported("while ... else")
            self.emit(ind, f"while ({self.truth(st.test)}) {{")
            self._block(st.body, ind + 1)
            self.emit(ind, "}")
        elif isinstance(st, ast.Break):
            self.emit(ind, "break;")
        elif isinstance(st, ast.Continue):
            self.emit(ind, "continue;")
        elif isinstance(st, ast.Pass):
            pass
        elif isinstance(st, ast.Try):
            # any exception deopts, so the handlers never run in C (they report events)
            if st.orelse or st.finalbody:
                raise _Unsupported("try ... else/finally")
            self.emit(ind, "{")
            self._block(st.body, ind + 1)
            self.emit(ind, "}")
        elif isinstance(st, ast.Expr):
            v = st.value
            if (isinstance(v, ast.Call) and isinstance(v.func, ast.Name)
                    and v.func.id == "_pack"):
                self._pack(v, ind)
            else:
                code, _ = self.expr(v)
                self.emit(ind, f"(void)({code});")
        else:
            raise _Unsupported(f"statement {type(st).__name__} at line {st.lineno}")

    def _pack(self, call: ast.Call, ind: int) -> None:
        a = call.args
        if (len(a) < 3 or not isinstance(a[0], ast.Name) or a[0].id != "_REC"
                or not isinstance(a[1], ast.Name) or a[1].id != "_roff"):
            raise _Unsupported("unexpected recording call")
        cols = len(a) - 2
        self.emit(ind, f"if (!rec || v__roff < 0 || v__roff + {8 * cols} > rec_len) goto deopt;")
        self.emit(ind, "{")
        self.emit(ind + 1, f"double row[{cols}];")
        for j, e in enumerate(a[2:]):
            code, ty = self.expr(e)
            self.emit(ind + 1, f"row[{j}] = {self._as_f(code, ty)};")
        self.emit(ind + 1, f"memcpy(rec + v__roff, row, {8 * cols});")
        self.emit(ind, "}")

    def _assign(self, tgt: ast.AST, value: ast.AST, ind: int) -> None:
        code, ty = self.expr(value)
        if isinstance(tgt, ast.Name):
            self._store_name(tgt.id, code, ty, ind)
        else:
            self._assign_code(tgt, code, ty, ind)

    def _assign_code(self, tgt: ast.AST, code: str, ty: str, ind: int) -> None:
        if isinstance(tgt, ast.Name):
            self._store_name(tgt.id, code, ty, ind)
            return
        if isinstance(tgt, ast.Subscript) and isinstance(tgt.value, ast.Name):
            name = tgt.value.id
            if name not in self.arrays:
                raise _Unsupported(f"item assignment into {name}, not an array")
            j = self.arrays[name]
            self.plan.mutated.add(self.plan.arrays[j])
            elem = self.plan.array_elem[j]
            if ty != elem and ty != _NEVER:
                raise _Unsupported(f"a {ty} stored into an array of {elem} ({name})")
            ix = self._index(j, tgt.slice)
            self.emit(ind, f"{{ int64_t ix_ = {ix}; A{j}[ix_] = {code}; }}")
            return
        raise _Unsupported("assignment to something other than a name or array item")

    def _store_name(self, name: str, code: str, ty: str, ind: int) -> None:
        if not _IDENT.match(name) or name in self.arrays or name in self.objects:
            raise _Unsupported(f"assignment to {name}")
        if name in ("_k", "_k0", "_n", "_every") or name in self.helpers:
            raise _Unsupported(f"assignment to {name}")
        self._bind_type(name, ty)
        if name in self.slot_of:
            self.assigned_slots.add(name)
        self.emit(ind, f"v_{name} = {code};")

    def _bind_type(self, name: str, ty: str) -> str:
        """A variable keeps one C type: the first assignment sets it, a different one refuses."""
        ty = self._concrete(ty)
        have = self.types.get(name)
        if have is None:
            self.types[name] = ty
        elif have != ty:
            raise _Unsupported(f"{name} holds a {have} and is assigned a {ty}")
        return ty

    def _concrete(self, ty: str) -> str:
        if ty == _NEVER:
            raise _Unsupported("a value that always faults")
        return ty

    # ----- expressions: (C text, type)
    def tmp(self) -> str:
        self.ntmp += 1
        return f"t{self.ntmp}_"

    def _var_type(self, name: str) -> str:
        ty = self.types.get(name)
        if ty is None:
            raise _Unsupported(f"{name} is used before it is assigned (or is not a number)")
        return ty

    def _name_load(self, name: str) -> str:
        self._var_type(name)
        return f"v_{name}"

    def truth(self, node: ast.AST) -> str:
        """C truth value of ``node`` in a test (and/or there need not yield bools)."""
        if isinstance(node, ast.BoolOp):
            op = " && " if isinstance(node.op, ast.And) else " || "
            return "(" + op.join(self.truth(v) for v in node.values) + ")"
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not):
            return f"(!{self.truth(node.operand)})"
        code, ty = self.expr(node)
        return self._truth_code(code, ty)

    @staticmethod
    def _truth_code(code: str, ty: str) -> str:
        if ty == _F:
            return f"(({code}) != 0.0)"
        if ty == _NEVER:
            return f"({code}, 0)"
        return f"(({code}) != 0)"

    @staticmethod
    def _as_f(code: str, ty: str) -> str:
        return code if ty == _F else f"((double)({code}))"

    def expr(self, node: ast.AST) -> tuple[str, str]:
        if isinstance(node, ast.Constant):
            v = node.value
            if isinstance(v, bool):
                return ("1" if v else "0"), _B
            if isinstance(v, int):
                if abs(v) > _INT_MAX:
                    raise _Unsupported(f"integer literal {v}")
                return f"((int64_t){v}LL)", _I
            if isinstance(v, float):
                return _hexf(v), _F
            raise _Unsupported(f"literal {v!r}")
        if isinstance(node, ast.Name):
            n = node.id
            if n == "_inf":
                return "HUGE_VAL", _F
            if n == "_nan":
                return '__builtin_nan("")', _F
            return self._name_load(n), self._var_type(n)
        if isinstance(node, ast.NamedExpr):
            code, ty = self.expr(node.value)
            name = node.target.id
            ty = self._bind_type(name, ty)
            if name in self.slot_of:
                raise _Unsupported(f"walrus into a state slot ({name})")
            return f"(v_{name} = {code})", ty
        if isinstance(node, ast.BinOp):
            return self._binop(node.op, self.expr(node.left), self.expr(node.right))
        if isinstance(node, ast.UnaryOp):
            code, ty = self.expr(node.operand)
            if isinstance(node.op, ast.Not):
                return f"(!{self._truth_code(code, ty)})", _B
            if isinstance(node.op, ast.USub):
                if ty == _F:
                    return f"(-({code}))", _F
                t = self.tmp()
                return (f"({{ int64_t {t}; if (__builtin_sub_overflow((int64_t)0,"
                        f" (int64_t)({code}), &{t})) goto deopt; {t}; }})"), _I
            if isinstance(node.op, ast.UAdd):
                return code, (_I if ty == _B else ty)
            if isinstance(node.op, ast.Invert) and ty in (_I, _B):
                return f"(~(int64_t)({code}))", _I
            raise _Unsupported(f"unary {type(node.op).__name__} on {ty}")
        if isinstance(node, ast.BoolOp):
            parts = [self.expr(v) for v in node.values]
            if any(ty != _B for _, ty in parts):
                raise _Unsupported("and/or used for a value that is not a bool")
            op = " && " if isinstance(node.op, ast.And) else " || "
            return "(" + op.join(f"({c})" for c, _ in parts) + ")", _B
        if isinstance(node, ast.Compare):
            return self._compare(node)
        if isinstance(node, ast.IfExp):
            test = self.truth(node.test)
            a, ta = self.expr(node.body)
            b, tb = self.expr(node.orelse)
            if ta == _NEVER and tb == _NEVER:
                raise _Unsupported("both branches fault")
            if ta == _NEVER:
                ta = tb
                a = f"({{ goto deopt; ({_CTYPE[tb]})0; }})"
            if tb == _NEVER:
                tb = ta
                b = f"({{ goto deopt; ({_CTYPE[ta]})0; }})"
            if ta != tb:
                raise _Unsupported(f"a conditional of a {ta} or a {tb}")
            return f"({test} ? ({a}) : ({b}))", ta
        if isinstance(node, ast.Subscript):
            if not isinstance(node.value, ast.Name) or node.value.id not in self.arrays:
                raise _Unsupported("subscript of something other than an array")
            j = self.arrays[node.value.id]
            return f"A{j}[{self._index(j, node.slice)}]", self.plan.array_elem[j]
        if isinstance(node, ast.Call):
            return self._call(node)
        raise _Unsupported(f"expression {type(node).__name__}")

    def _index(self, j: int, node: ast.AST) -> str:
        code, ty = self.expr(node)
        if ty not in (_I, _B):
            raise _Unsupported("an array index that is not an int")
        t = self.tmp()
        return (f"({{ int64_t {t} = ({code}); if ({t} < 0) {t} += L{j};"
                f" if ({t} < 0 || {t} >= L{j}) goto deopt; {t}; }})")

    def _binop(self, op: ast.operator, left: tuple[str, str], right: tuple[str, str]
               ) -> tuple[str, str]:
        (a, ta), (b, tb) = left, right
        if _NEVER in (ta, tb):
            raise _Unsupported("arithmetic on a value that always faults")
        ints = ta in (_I, _B) and tb in (_I, _B)
        if isinstance(op, (ast.Add, ast.Sub, ast.Mult)):
            if ints:
                fn = {ast.Add: "add", ast.Sub: "sub", ast.Mult: "mul"}[type(op)]
                t = self.tmp()
                return (f"({{ int64_t {t}; if (__builtin_{fn}_overflow((int64_t)({a}), "
                        f"(int64_t)({b}), &{t})) goto deopt; {t}; }})"), _I
            sym = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*"}[type(op)]
            return f"({self._as_f(a, ta)} {sym} {self._as_f(b, tb)})", _F
        if isinstance(op, ast.Div):
            x, y = self.tmp(), self.tmp()
            if ints:  # exact only while both convert exactly (|n| <= 2**53)
                return (f"({{ int64_t {x} = ({a}), {y} = ({b}); if ({y} == 0 || {x} > (1LL << 53)"
                        f" || {x} < -(1LL << 53) || {y} > (1LL << 53) || {y} < -(1LL << 53))"
                        f" goto deopt; (double){x} / (double){y}; }})"), _F
            return (f"({{ double {x} = {self._as_f(a, ta)}, {y} = {self._as_f(b, tb)};"
                    f" if ({y} == 0.0) goto deopt; {x} / {y}; }})"), _F
        if isinstance(op, (ast.Mod, ast.FloorDiv)):
            x, y, r = self.tmp(), self.tmp(), self.tmp()
            if ints:
                if isinstance(op, ast.Mod):
                    return (f"({{ int64_t {x} = ({a}), {y} = ({b}); if ({y} == 0) goto deopt;"
                            f" int64_t {r} = {x} % {y}; if ({r} != 0 && (({r} < 0) != ({y} < 0)))"
                            f" {r} += {y}; {r}; }})"), _I
                return (f"({{ int64_t {x} = ({a}), {y} = ({b}); if ({y} == 0 || ({y} == -1 && "
                        f"{x} == INT64_MIN)) goto deopt; int64_t {r} = {x} / {y}; if (({x} % {y}"
                        f" != 0) && (({x} < 0) != ({y} < 0))) {r} -= 1; {r}; }})"), _I
            if isinstance(op, ast.Mod):  # CPython float_rem
                return (f"({{ double {x} = {self._as_f(a, ta)}, {y} = {self._as_f(b, tb)};"
                        f" if ({y} == 0.0) goto deopt; double {r} = fmod({x}, {y});"
                        f" if ({r} != 0.0) {{ if (({y} < 0) != ({r} < 0)) {r} += {y}; }}"
                        f" else {r} = copysign(0.0, {y}); {r}; }})"), _F
            raise _Unsupported("float floor division")
        if isinstance(op, (ast.BitAnd, ast.BitOr, ast.BitXor)) and ints:
            sym = {ast.BitAnd: "&", ast.BitOr: "|", ast.BitXor: "^"}[type(op)]
            res = _B if ta == tb == _B else _I
            return f"((int64_t)({a}) {sym} (int64_t)({b}))", res
        if isinstance(op, (ast.LShift, ast.RShift)) and ints:
            x, y = self.tmp(), self.tmp()
            if isinstance(op, ast.RShift):
                return (f"({{ int64_t {x} = ({a}), {y} = ({b}); if ({y} < 0) goto deopt;"
                        f" {y} > 63 ? ({x} < 0 ? -1 : 0) : ({x} >> {y}); }})"), _I
            return (f"({{ int64_t {x} = ({a}), {y} = ({b}); if ({y} < 0 || {y} > 62 ||"
                    f" {x} > (INT64_MAX >> {y}) || {x} < (INT64_MIN >> {y})) goto deopt;"
                    f" (int64_t)((uint64_t){x} << {y}); }})"), _I
        raise _Unsupported(f"operator {type(op).__name__} on {ta}, {tb}")

    def _compare(self, node: ast.Compare) -> tuple[str, str]:
        ops = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==",
               ast.NotEq: "!="}
        left = self.expr(node.left)
        if len(node.ops) == 1 and isinstance(node.ops[0], (ast.Is, ast.IsNot)):
            r = node.comparators[0]
            if not (isinstance(r, ast.Constant) and r.value is None):
                raise _Unsupported("`is` with something other than None")
            # a number is never None
            val = "0" if isinstance(node.ops[0], ast.Is) else "1"
            return f"((void)({left[0]}), {val})", _B
        terms = [left] + [self.expr(c) for c in node.comparators]
        if any(ty == _NEVER for _, ty in terms):
            raise _Unsupported("comparison with a value that always faults")
        for op in node.ops:
            if type(op) not in ops:
                raise _Unsupported(f"comparison {type(op).__name__}")
        if len(node.ops) == 1:
            (a, ta), (b, tb) = terms
            return f"({self._cmp_operand(a, ta, tb)} {ops[type(node.ops[0])]} " \
                   f"{self._cmp_operand(b, tb, ta)})", _B
        names = []
        decl = []
        for code, ty in terms[1:-1]:  # middle terms evaluate once
            t = self.tmp()
            names.append((t, ty))
            decl.append((t, ty, code))
        seq = [terms[0]] + [(t, ty) for t, ty in names] + [terms[-1]]
        parts = []
        for i, op in enumerate(node.ops):
            (a, ta), (b, tb) = seq[i], seq[i + 1]
            parts.append(f"({self._cmp_operand(a, ta, tb)} {ops[type(op)]} "
                         f"{self._cmp_operand(b, tb, ta)})")
        # left to right with short-circuit, each middle term evaluated just before its use
        text = parts[-1]
        for i in range(len(decl) - 1, -1, -1):
            t, ty, code = decl[i]
            text = f"({{ {_CTYPE[ty]} {t} = ({code}); ({parts[i]}) && {text}; }})"
        return text, _B

    @staticmethod
    def _cmp_operand(code: str, ty: str, other: str) -> str:
        if ty == _F or other != _F:
            return f"({code})"
        return f"((double)({code}))"

    def _call(self, node: ast.Call) -> tuple[str, str]:
        if node.keywords or not isinstance(node.func, ast.Name):
            raise _Unsupported(f"a call the translation does not know: {ast.unparse(node)[:80]}")
        f = node.func.id
        if f == "_flt":
            return "({ goto deopt; 0; })", _NEVER
        if f == "len" and len(node.args) == 1 and isinstance(node.args[0], ast.Name) \
                and node.args[0].id in self.arrays:
            return f"L{self.arrays[node.args[0].id]}", _I
        if f != "abs" and f not in self.helpers:
            raise _Unsupported(f"call of {f}")
        args = [self.expr(a) for a in node.args]
        if any(ty == _NEVER for _, ty in args):
            raise _Unsupported(f"{f}() of a value that always faults")
        if f in _MATH1 and len(args) == 1:
            x, r = self.tmp(), self.tmp()
            return (f"({{ double {x} = {self._as_f(*args[0])}; errno = 0; double {r} = "
                    f"{_MATH1[f]}({x}); if (vc_math_bad({x}, {r})) goto deopt; {r}; }})"), _F
        if f in _CMATH1 and len(args) == 1:
            return f"{_CMATH1[f]}({self._as_f(*args[0])})", _F
        if f == "abs" and len(args) == 1:
            code, ty = args[0]
            if ty == _F:
                return f"fabs({code})", _F
            x = self.tmp()
            return (f"({{ int64_t {x} = ({code}); if ({x} == INT64_MIN) goto deopt;"
                    f" {x} < 0 ? -{x} : {x}; }})"), _I
        if f == "_copysign" and len(args) == 2:
            return f"copysign({self._as_f(*args[0])}, {self._as_f(*args[1])})", _F
        if f == "_div0" and len(args) == 2:
            return f"vc_div0({self._as_f(*args[0])}, {self._as_f(*args[1])})", _F
        if f == "_float" and len(args) == 1:
            return self._as_f(*args[0]), _F
        if f in ("_round", "_floor", "_ceil", "_int") and len(args) == 1:
            code, ty = args[0]
            if ty != _F:
                return f"((int64_t)({code}))", _I
            fn = {"_round": "nearbyint", "_floor": "floor", "_ceil": "ceil", "_int": "trunc"}[f]
            x = self.tmp()
            return (f"({{ double {x} = ({code}); if (!(fabs({x}) < 4.0e18)) goto deopt;"
                    f" (int64_t){fn}({x}); }})"), _I
        if f == "_toint" and len(args) == 1:
            x = self.tmp()
            return (f"({{ double {x} = {self._as_f(*args[0])}; (-2147483649.0 < {x} && {x} <"
                    f" 2147483648.0) ? (int64_t)trunc({x}) : (int64_t)(-2147483648LL); }})"), _I
        if f in ("_idiv", "_imod") and len(args) == 2:
            (a, ta), (b, tb) = args
            if ta not in (_I, _B) or tb not in (_I, _B):
                raise _Unsupported(f"{f}() of floats")
            x, y, q = self.tmp(), self.tmp(), self.tmp()
            if f == "_idiv":
                return (f"({{ int64_t {x} = ({a}), {y} = ({b}); if ({y} == 0 || {x} == INT64_MIN"
                        f" || {y} == INT64_MIN) goto deopt; int64_t {q} = ({x} < 0 ? -{x} : {x})"
                        f" / ({y} < 0 ? -{y} : {y}); vc_wrap32((({x} < 0) == ({y} < 0)) ? {q} :"
                        f" -{q}); }})"), _I
            return (f"({{ int64_t {x} = ({a}), {y} = ({b}); if ({y} == 0 || {x} == INT64_MIN"
                    f" || {y} == INT64_MIN) goto deopt; int64_t {q} = ({x} < 0 ? -{x} : {x})"
                    f" % ({y} < 0 ? -{y} : {y}); {x} < 0 ? -{q} : {q}; }})"), _I
        if f == "_c_quantize" and len(args) == 2:
            x, bad = self.tmp(), self.tmp()
            return (f"({{ int {bad} = 0; double {x} = vc_quantize({self._as_f(*args[0])}, "
                    f"{self._as_f(*args[1])}, &{bad}); if ({bad}) goto deopt; {x}; }})"), _F
        if f == "_atan2" and len(args) == 2:
            # CPython special-cases zeros, infinities and NaN itself: those ticks deopt
            y, x = self.tmp(), self.tmp()
            return (f"({{ double {y} = {self._as_f(*args[0])}, {x} = {self._as_f(*args[1])};"
                    f" if (!({y} - {y} == 0.0 && {x} - {x} == 0.0 && {y} != 0.0 && {x} != 0.0))"
                    f" goto deopt; atan2({y}, {x}); }})"), _F
        if f == "_c_pow" and len(args) == 2:
            # finite, non-zero base, real result: math.pow is libm's pow (overflow: the same
            # infinities c_pow returns); the other cases deopt
            x, y = self.tmp(), self.tmp()
            return (f"({{ double {x} = {self._as_f(*args[0])}, {y} = {self._as_f(*args[1])};"
                    f" if (!({x} - {x} == 0.0 && {y} - {y} == 0.0 && {x} != 0.0 && ({x} > 0.0"
                    f" || {y} == floor({y})))) goto deopt; pow({x}, {y}); }})"), _F
        if f == "_c_fmod" and len(args) == 2:
            return f"fmod({self._as_f(*args[0])}, {self._as_f(*args[1])})", _F
        raise _Unsupported(f"call of {f} with {len(args)} arguments")

    # ----- the C function
    def _function(self) -> str:
        p = self.plan
        lines = [_HEADER, "static int64_t vc_tick(char *st, char *rec, int64_t rec_len, void **ap,"
                 " int64_t *al, char **bk, int64_t v__k0, int64_t v__n, int64_t v__roff,"
                 " int64_t v__every, int64_t *out)", "{"]
        w = lines.append
        w("    double *SD = (double *)st; int64_t *SI = (int64_t *)st;")
        for name, ty in sorted(self.types.items()):
            if name in ("_k0", "_n", "_roff", "_every"):
                continue
            i = self.slot_of.get(name)
            if i is None:
                w(f"    {_CTYPE[ty]} v_{name} = 0;")
            elif ty == _F:
                w(f"    double v_{name} = SD[{i}];")
            elif ty == _I:
                w(f"    int64_t v_{name} = SI[{i}];")
            else:
                w(f"    int v_{name} = (SI[{i}] & 0xff) != 0;")
        for j, (slot, elem) in enumerate(zip(p.arrays, p.array_elem, strict=True)):
            w(f"    {_CTYPE[elem]} *A{j} = ({_CTYPE[elem]} *)ap[{j}]; int64_t L{j} = al[{j}];"
              f"  /* S[{slot}] */")
        mutated = [j for j, s in enumerate(p.arrays) if s in p.mutated]
        w("    int64_t roff0 = v__roff;")
        w("    v__k = v__k0;")
        w("    for (v__k = v__k0; v__k < v__k0 + v__n; v__k++) {")
        w("        roff0 = v__roff;")
        store = []
        for i in p.rebound:
            name = next(n for n, s in self.slot_of.items() if s == i)
            ty = self.types[name]
            if ty == _F:
                store.append(f"SD[{i}] = v_{name};")
            else:
                store.append(f"SI[{i}] = (int64_t)v_{name};")
        for s in store:  # the state at the start of this tick, should it deopt
            w("        " + s)
        for j in mutated:
            w(f"        memcpy(bk[{j}], A{j}, (size_t)L{j} * 8);")
        lines.extend(self.body_lines)
        w("    }")
        w("    out[0] = v__k; out[1] = v__roff;")
        for s in store:
            w("    " + s)
        w("    return 0;")
        w("deopt:")
        for j in mutated:
            w(f"    memcpy(A{j}, bk[{j}], (size_t)L{j} * 8);")
        w("    out[0] = v__k; out[1] = roff0;")
        w("    return 1;")
        w("}")
        lines.extend(self._sync_functions())
        return "\n".join(lines) + "\n"

    def _sync_functions(self) -> list[str]:
        """vc_call: the state list -> C state, the ticks, the rebound slots -> the list.

        Every scalar must have its exact type (float, int, bool) and every array item too,
        else the call is left to Python (status 2); a value written back replaces the list's
        item only where it changed (bit for bit), as the Python tick's result would compare.
        """
        p = self.plan
        n = p.nslots
        L_ = ["", "#define VC_SAME(a, b) (memcmp(&(a), &(b), 8) == 0)",
              "static int64_t vc_call(PyObject *S, int64_t *ctx, char *rec, int64_t rec_len,"
              " int64_t k0, int64_t n, int64_t roff, int64_t every, int64_t *out)", "{",
              "    char *st = (char *)ctx[0]; void **ap = (void **)ctx[1];"
              " int64_t *al = (int64_t *)ctx[2]; int64_t *acap = (int64_t *)ctx[3];"
              " char **bk = (char **)ctx[4]; PyObject **acache = (PyObject **)ctx[5];",
              "    double *SD = (double *)st; int64_t *SI = (int64_t *)st; PyObject *o;",
              "    int ov = 0; Py_ssize_t m, q;",
              f"    if (!PyList_CheckExact(S) || PyList_GET_SIZE(S) != {n}) return 2;"]
        w = L_.append
        for i, k in enumerate(p.kinds):
            if k == _F:
                w(f"    o = PyList_GET_ITEM(S, {i}); if (!PyFloat_CheckExact(o)) return 2;"
                  f" SD[{i}] = PyFloat_AS_DOUBLE(o);")
            elif k == _I:
                w(f"    o = PyList_GET_ITEM(S, {i}); if (!PyLong_CheckExact(o)) return 2;"
                  f" SI[{i}] = PyLong_AsLongLongAndOverflow(o, &ov); if (ov) return 2;")
            elif k == _B:
                w(f"    o = PyList_GET_ITEM(S, {i}); if (o == Py_True) SI[{i}] = 1;"
                  f" else if (o == Py_False) SI[{i}] = 0; else return 2;")
        for j, slot in enumerate(p.arrays):
            elem = p.array_elem[j]
            cached = slot not in p.mutated and (slot in p.refilled
                                                or isinstance(self.initial[slot], tuple))
            check = "PyFloat_CheckExact" if elem == _F else "PyLong_CheckExact"
            get = ("((double *)ap[{j}])[q] = PyFloat_AS_DOUBLE(it);" if elem == _F else
                   "((int64_t *)ap[{j}])[q] = PyLong_AsLongLongAndOverflow(it, &ov);"
                   " if (ov) return 2;").format(j=j)
            w(f"    o = PyList_GET_ITEM(S, {slot});")
            cond = f"o != acache[{j}]" if cached else "1"
            w(f"    if ({cond}) {{")
            if slot in p.mutated:
                w("        if (!PyList_CheckExact(o)) return 2;")
            w("        if (PyList_CheckExact(o)) m = PyList_GET_SIZE(o);"
              " else if (PyTuple_CheckExact(o)) m = PyTuple_GET_SIZE(o); else return 2;")
            w(f"        if (m > acap[{j}] || !ap[{j}]) {{ size_t c = m < 8 ? 16 : (size_t)(2 * m);"
              f" void *a = PyMem_Realloc(ap[{j}], c * 8);"
              f" if (!a) {{ PyErr_NoMemory(); return -1; }}"
              f" ap[{j}] = a; a = PyMem_Realloc(bk[{j}], c * 8); if (!a) {{ PyErr_NoMemory();"
              f" return -1; }} bk[{j}] = a; acap[{j}] = (int64_t)c; }}")
            w("        PyObject **items = PyList_CheckExact(o) ? ((PyListObject *)o)->ob_item"
              " : ((PyTupleObject *)o)->ob_item;")
            w(f"        for (q = 0; q < m; q++) {{ PyObject *it = items[q]; if (!{check}(it))"
              f" {{ Py_CLEAR(acache[{j}]); return 2; }} {get} }}")
            w(f"        al[{j}] = m;")
            if cached:
                w(f"        Py_INCREF(o); Py_XSETREF(acache[{j}], o);")
            w("    }")
        w("    int64_t rc = vc_tick(st, rec, rec_len, ap, al, bk, k0, n, roff, every, out);")
        for i in p.rebound:
            k = p.kinds[i]
            w(f"    o = PyList_GET_ITEM(S, {i});")
            if k == _F:
                w(f"    if (!(PyFloat_CheckExact(o) && VC_SAME(((PyFloatObject *)o)->ob_fval,"
                  f" SD[{i}]))) {{ PyObject *v = PyFloat_FromDouble(SD[{i}]); if (!v) return -1;"
                  f" PyList_SetItem(S, {i}, v); }}")
            elif k == _I:
                w(f"    if (!(PyLong_CheckExact(o) && PyLong_AsLongLongAndOverflow(o, &ov) =="
                  f" SI[{i}] && !ov)) {{ PyObject *v = PyLong_FromLongLong(SI[{i}]); if (!v)"
                  f" return -1; PyList_SetItem(S, {i}, v); }}")
            else:
                w(f"    {{ PyObject *v = SI[{i}] ? Py_True : Py_False; if (o != v) {{"
                  f" Py_INCREF(v); PyList_SetItem(S, {i}, v); }} }}")
        for j, slot in enumerate(p.arrays):
            if slot not in p.mutated:
                continue
            elem = p.array_elem[j]
            w(f"    o = PyList_GET_ITEM(S, {slot}); m = al[{j}];")
            if elem == _F:
                w(f"    for (q = 0; q < m; q++) {{ PyObject *it = PyList_GET_ITEM(o, q);"
                  f" double d = ((double *)ap[{j}])[q]; if (!(PyFloat_CheckExact(it) &&"
                  f" VC_SAME(((PyFloatObject *)it)->ob_fval, d))) {{ PyObject *v ="
                  f" PyFloat_FromDouble(d); if (!v) return -1; PyList_SetItem(o, q, v); }} }}")
            else:
                w(f"    for (q = 0; q < m; q++) {{ int64_t d = ((int64_t *)ap[{j}])[q];"
                  f" PyObject *v = PyLong_FromLongLong(d); if (!v) return -1;"
                  f" PyList_SetItem(o, q, v); }}")
        w("    return rc;")
        w("}")
        L_.append(_MODULE.replace("NARRAYS", str(len(p.arrays))))
        return L_


def translate(source: str, initial: list[Any]) -> TickPlan:
    """The C translation of a station's tick source; raises TickBuildError with the reason."""
    return _Translator(source, initial).run()


# ----- building


def cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "vcontroller" / "ticks"


def _compiler() -> list[str]:
    import shutil

    cc = os.environ.get("CC") or "gcc"
    parts = cc.split()
    if not parts or shutil.which(parts[0]) is None:
        raise TickBuildError(f"no C compiler ({cc!r} not found)")
    return parts


_VERSIONS: dict[tuple[str, ...], str] = {}


def _compiler_version(cc: list[str]) -> str:
    import subprocess

    key = tuple(cc)
    if key not in _VERSIONS:
        try:
            r = subprocess.run([*cc, "--version"], capture_output=True, text=True, timeout=30)
        except (OSError, subprocess.SubprocessError) as exc:
            raise TickBuildError(f"C compiler {cc[0]!r} does not run: {exc}") from None
        if r.returncode != 0:
            raise TickBuildError(f"C compiler {cc[0]!r} does not run: {r.stderr.strip()[:200]}")
        _VERSIONS[key] = r.stdout
    return _VERSIONS[key]


def build_library(csource: str, log: Callable[[str], None] | None = None) -> tuple[Path, str]:
    """The extension module of ``csource`` (its file and name), from the cache or compiled."""
    import hashlib
    import sys
    import sysconfig
    import tempfile

    cc = _compiler()
    version = _compiler_version(cc)
    include = sysconfig.get_paths()["include"]
    if not os.path.exists(os.path.join(include, "Python.h")):
        raise TickBuildError(f"no Python.h in {include} (the Python development headers)")
    # -O1 for very large ticks (a 6-DOF station's): -O2 takes minutes there for little gain
    opt = ["-O1"] if len(csource) > LARGE_SOURCE else []
    flags = [*CFLAGS, *opt, f"-I{include}"]
    name = "vctick_" + hashlib.sha256(csource.encode()).hexdigest()[:20]
    csource = csource.replace("MODNAME", name)
    key = hashlib.sha256("\0".join([csource, version, " ".join(cc), *flags,
                                     sys.version]).encode())
    file = f"tick-{key.hexdigest()[:32]}.so"
    try:
        d = cache_dir()
        lib = d / file
        if lib.exists():
            return lib, name
        d.mkdir(parents=True, exist_ok=True)
        return _compile(cc, flags, csource, d, lib), name
    except OSError:
        # a cache this user may not read or write (another user's HOME, not a directory):
        # build in a private temporary directory, removed when the process ends
        import atexit
        import shutil

        d = Path(tempfile.mkdtemp(prefix="vcontroller-ticks-"))
        atexit.register(shutil.rmtree, d, True)
        return _compile(cc, flags, csource, d, d / file), name


def _compile(cc: list[str], flags: list[str], csource: str, d: Path, lib: Path) -> Path:
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory(dir=d, prefix=".build-") as tmp:
        src = Path(tmp) / "tick.c"
        src.write_text(csource)
        obj = Path(tmp) / "tick.so"
        try:
            r = subprocess.run([*cc, *flags, "-o", str(obj), str(src), "-lm"],
                               capture_output=True, text=True, timeout=600)
        except (OSError, subprocess.SubprocessError) as exc:
            raise TickBuildError(f"C compiler failed: {exc}") from None
        if r.returncode != 0:
            first = (r.stderr.strip().splitlines() or ["?"])[0]
            raise TickBuildError(f"C compiler failed: {first[:300]}")
        os.replace(obj, lib)  # atomic: parallel builders of one station agree
    return lib


class CompiledTick(functools.partial):
    """Drop-in replacement of the Python tick function: same arguments, same results.

    A partial of the extension's ``vc_run`` (the call path stays in C): it reads the state
    list into the C state, runs the C ticks, writes back the slots the tick rebinds and runs
    any tick the C code leaves to Python through ``python_fn``; a call whose state holds a
    value of an unexpected type runs wholly in Python.
    """

    plan: TickPlan
    python_fn: Callable

    @property
    def deopts(self) -> int:
        """Ticks run by the Python function (events, noise refills, faults)."""
        return int(self._ctx[6])

    @property
    def fallbacks(self) -> int:
        """Calls run wholly in Python (a slot or array item of another type)."""
        return int(self._ctx[7])


def _load(plan: TickPlan, lib: Path, name: str, python_fn: Callable) -> CompiledTick:
    import importlib.machinery
    import importlib.util
    import weakref

    loader = importlib.machinery.ExtensionFileLoader(name, str(lib))
    spec = importlib.util.spec_from_file_location(name, str(lib), loader=loader)
    if spec is None:
        raise TickBuildError(f"compiled tick does not load from {lib}")
    mod = importlib.util.module_from_spec(spec)
    loader.exec_module(mod)
    na = max(1, len(plan.arrays))
    state = ctypes.create_string_buffer(8 * max(1, plan.nslots))
    parts = [(ctypes.c_void_p * na)(), (ctypes.c_int64 * na)(), (ctypes.c_int64 * na)(),
             (ctypes.c_void_p * na)(), (ctypes.c_void_p * na)()]
    ctx = (ctypes.c_int64 * 8)(ctypes.addressof(state), *(ctypes.addressof(x) for x in parts))
    tick = CompiledTick(mod.vc_run, ctypes.addressof(ctx), python_fn)
    tick.plan = plan
    tick.python_fn = python_fn
    tick._ctx = ctx
    tick._keep = (state, parts, mod)
    # the finalizer keeps the context's buffers alive until it has freed the arrays
    weakref.finalize(tick, _release, mod.vc_release, ctx, parts, state)
    return tick


def _release(release: Callable, ctx: Any, *buffers: Any) -> None:
    release(ctypes.addressof(ctx))


def build_compiled_tick(program, python_fn: Callable,
                        log: Callable[[str], None] | None = None) -> CompiledTick:
    """The compiled tick of a built station (a StationProgram); raises TickBuildError."""
    try:
        plan = translate(program.source, list(program.initial))
    except TickBuildError:
        raise
    except (RecursionError, ValueError, KeyError, AttributeError) as exc:
        raise TickBuildError(f"translation failed: {exc!r}") from None
    lib, name = build_library(plan.csource, log)
    try:
        tick = _load(plan, lib, name, python_fn)
    except (OSError, ImportError) as exc:
        raise TickBuildError(f"compiled tick does not load: {exc}") from None
    return tick


def tick_mode(cfg) -> str:
    """The engine asked for: VCONTROLLER_TICK, else the station's [station] tick."""
    env = os.environ.get(ENV_TICK, "").strip().lower()
    if env:
        if env not in TICK_MODES:
            raise TickBuildError(f"{ENV_TICK}={env!r}: expected one of {', '.join(TICK_MODES)}")
        return env
    return getattr(cfg, "tick", DEFAULT_TICK)


def select_tick(program, python_fn: Callable, log: Callable[[str], None]) -> Callable:
    """The tick function a runtime uses: compiled or Python, per docs/running.md."""
    try:
        mode = tick_mode(program.cfg)
    except TickBuildError as exc:
        from vcontroller.station.signals import StationBuildError

        raise StationBuildError([str(exc)]) from None
    if mode == "python":
        return python_fn
    try:
        return build_compiled_tick(program, python_fn, log)
    except TickBuildError as exc:
        if mode == "compiled":
            from vcontroller.station.signals import StationBuildError

            where = (f"{ENV_TICK}=compiled" if os.environ.get(ENV_TICK)
                     else 'station.tick = "compiled"')
            raise StationBuildError([f"{where}: the tick cannot be compiled: {exc}"]) from None
        log(f'station "{program.cfg.name}": running the Python tick ({exc})')
        return python_fn
