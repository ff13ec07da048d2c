"""Safe arithmetic expressions of time, for reference velocities such as ``3 - 0.25*cos(0.24*t)``.

The text is parsed with :mod:`ast` and every node is checked against a whitelist (numbers, the
name ``t``, the constants ``pi``, ``e``, ``tau``, arithmetic operators and the functions of
:data:`FUNCTIONS`); the checked tree is then turned into nested Python closures. Nothing is ever
passed to ``eval``/``exec``.
"""

from __future__ import annotations

import ast
import math
import operator
from collections.abc import Callable

Expr = Callable[[float], float]


class ExprError(ValueError):
    """The expression does not parse or uses something other than t and math functions."""


def _sign(a: float) -> float:
    return float((a > 0) - (a < 0))


def _floor(a: float) -> float:
    """math.floor as a float: an int result would let ``**`` build unbounded integers."""
    return float(math.floor(a))


def _ceil(a: float) -> float:
    return float(math.ceil(a))


def _pow(a: float, b: float) -> float:
    """``a ** b`` on reals: a negative base to a fractional power is a domain error, not complex."""
    r = a**b
    if isinstance(r, complex):
        raise ValueError(f"negative base to a fractional power (({a!r}) ** {b!r})")
    return r


def _show(text: str, limit: int = 60) -> str:
    """``text`` repr'd for a message (one line), cut to ``limit`` characters."""
    r = repr(text)
    return r if len(r) <= limit else r[: limit - 2] + "…" + r[-1]


FUNCTIONS: dict[str, Callable[..., float]] = {
    "sin": math.sin,
    "cos": math.cos,
    "tan": math.tan,
    "asin": math.asin,
    "acos": math.acos,
    "atan": math.atan,
    "atan2": math.atan2,
    "sinh": math.sinh,
    "cosh": math.cosh,
    "tanh": math.tanh,
    "exp": math.exp,
    "log": math.log,
    "sqrt": math.sqrt,
    "abs": abs,
    "floor": _floor,
    "ceil": _ceil,
    "min": min,
    "max": max,
    "sign": _sign,
    "hypot": math.hypot,
}
CONSTANTS = {"pi": math.pi, "e": math.e, "tau": math.tau}
_BINOPS: dict[type, Callable[[float, float], float]] = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
    ast.Pow: _pow,
    ast.Mod: operator.mod,
}
_UNOPS: dict[type, Callable[[float], float]] = {ast.USub: operator.neg, ast.UAdd: operator.pos}
MAX_LENGTH = 500


def compile_expr(text: str) -> Expr:
    """Parse ``text`` into a function of t. Raises :class:`ExprError` with a one-line reason."""
    if not isinstance(text, str):
        raise ExprError(f"expected an expression string, got {type(text).__name__}")
    if len(text) > MAX_LENGTH:
        raise ExprError(f"expression longer than {MAX_LENGTH} characters")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        col = f" at column {exc.offset}" if exc.offset else ""
        raise ExprError(f"does not parse{col}: {_show(text)}") from None
    fn = _build(tree.body)
    try:  # a probe at t = 0 catches e.g. a call with the wrong number of arguments
        value = fn(0.0)
    except (ValueError, ZeroDivisionError, OverflowError):
        value = 0.0  # a domain error at one t is the user's right (log(t) at 0); checked later
    except TypeError as exc:
        raise ExprError(f"bad call in {_show(text)}: {exc}") from None
    if not isinstance(value, int | float):
        raise ExprError(f"{_show(text)} does not evaluate to a number")
    return fn


def _build(node: ast.AST) -> Expr:
    if isinstance(node, ast.Constant):
        if isinstance(node.value, bool) or not isinstance(node.value, int | float):
            raise ExprError(f"only numbers are allowed as constants, not {node.value!r}")
        try:
            c = float(node.value)
        except OverflowError:
            raise ExprError(f"number {_show(str(node.value))} is too large") from None
        return lambda t: c
    if isinstance(node, ast.Name):
        if node.id == "t":
            return lambda t: t
        if node.id in CONSTANTS:
            c = CONSTANTS[node.id]
            return lambda t: c
        raise ExprError(f"unknown name {node.id!r}: only t, pi, e, tau and math functions")
    if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
        op = _BINOPS[type(node.op)]
        a, b = _build(node.left), _build(node.right)
        return lambda t: op(a(t), b(t))
    if isinstance(node, ast.UnaryOp) and type(node.op) in _UNOPS:
        uop = _UNOPS[type(node.op)]
        a = _build(node.operand)
        return lambda t: uop(a(t))
    if isinstance(node, ast.Call):
        if isinstance(node.func, ast.Attribute):
            attr = node.func.attr
            hint = f"write {attr}(…)" if attr in FUNCTIONS else "use only the named math functions"
            raise ExprError(f"attribute access {_show(ast.unparse(node.func))} is not allowed; "
                            f"{hint}")
        if not isinstance(node.func, ast.Name):
            raise ExprError(f"{_show(ast.unparse(node.func))} cannot be called; "
                            "only the named math functions can")
        if node.func.id not in FUNCTIONS:
            raise ExprError(f"unknown function {node.func.id!r}; "
                            f"allowed: {', '.join(sorted(FUNCTIONS))}")
        if node.keywords:
            raise ExprError("keyword arguments are not allowed")
        f = FUNCTIONS[node.func.id]
        args = [_build(a) for a in node.args]
        if len(args) == 1:
            (a0,) = args
            return lambda t: f(a0(t))
        return lambda t: f(*(a(t) for a in args))
    raise ExprError(f"{_show(ast.unparse(node))} is not allowed (only arithmetic on t and numbers)")
