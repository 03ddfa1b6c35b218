"""The emitters' statements as Python for Dr.Jit: the Mitsuba 3 plugin's evaluation, pdf and sampler.

The per-lobe emitters (``_codegen``, ``_sampling_code``) write one small C-like language whatever the dialect:
``float x = e;``, ``x = e;``, ``x += e;``, ``if (c) {…} else {…}``, ``for (int k = 0; k < N; ++k) {…}``,
blocks, and expressions with ``?:``, ``&&``, ``||``, ``!``, comparisons, arithmetic, calls and constant-array
indexing. With the Dr.Jit dialect (``dr.sqrt``, ``wi.x``, Python tuples for the constant arrays) the tokens
are already Python's; :func:`translate` parses that language and prints it as Python in one of two modes:

* ``vector`` — Dr.Jit arrays (Mitsuba's JIT variants, ``llvm_ad_rgb``): every lane runs every statement, so a
  ternary becomes ``dr.select`` and an ``if`` is if-converted: inside a branch, an assignment to a variable
  declared outside it becomes ``x = dr.select(mask, new, x)`` with the branch's mask (the conjunction of the
  conditions that lead to it). A loop of constant trip count is a Python loop (unrolled when traced).
* ``scalar`` — Python floats (``scalar_rgb``): ternaries are Python's conditional expressions and ``if`` is
  Python's, so an untaken branch is not evaluated (Python raises on a division by zero where C gives inf).

The language is the emitters' own, not C: anything else is a ``SyntaxError`` naming the token; the tests
translate every lobe form (both modes for seven of them, tests/test_mitsuba.py) so a user never meets one.
"""

from __future__ import annotations

import re

_TOKEN = re.compile(r"\s*(?:(\d+\.?\d*(?:[eE][-+]?\d+)?)|([A-Za-z_][\w.]*)|(&&|\|\||<=|>=|==|!=|\+\+|\+=|[-+*/<>!?:()\[\],;={}]))")
_PRECEDENCE = {"||": 1, "&&": 2, "<": 3, ">": 3, "<=": 3, ">=": 3, "==": 3, "!=": 3, "+": 4, "-": 4, "*": 5, "/": 5}


def _tokens(text: str) -> list[str]:
    out, pos = [], 0
    text = text.rstrip()
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if not m or m.end() == pos:
            raise SyntaxError(f"emitted code: unexpected character at {text[pos:pos + 30]!r}")
        out.append(m.group(m.lastindex))
        pos = m.end()
    return out


class _Parser:
    def __init__(self, text: str):
        self.t = _tokens(text)
        self.k = 0

    def peek(self, ahead: int = 0):
        j = self.k + ahead
        return self.t[j] if j < len(self.t) else None

    def take(self, expected: str | None = None) -> str:
        tok = self.peek()
        if tok is None or (expected is not None and tok != expected):
            raise SyntaxError(f"emitted code: expected {expected!r}, found {tok!r} (token {self.k})")
        self.k += 1
        return tok

    # statements
    def statements(self, until: str | None = None) -> list:
        out = []
        while self.peek() is not None and self.peek() != until:
            out.append(self.statement())
        return out

    def block(self) -> list:
        self.take("{")
        body = self.statements("}")
        self.take("}")
        return body

    def statement(self):
        tok = self.peek()
        if tok == "{":
            return ("block", self.block())
        if tok == "float":
            self.take()
            name = self.take()
            self.take("=")
            e = self.expr()
            self.take(";")
            return ("decl", name, e)
        if tok == "if":
            self.take()
            self.take("(")
            cond = self.expr()
            self.take(")")
            then = self.block()
            other = None
            if self.peek() == "else":
                self.take()
                other = [self.statement()] if self.peek() == "if" else self.block()
            return ("if", cond, then, other)
        if tok == "for":
            self.take()
            self.take("(")
            self.take("int")
            var = self.take()
            self.take("=")
            start = int(self.take())
            self.take(";")
            self.take(var)
            self.take("<")
            stop = int(self.take())
            self.take(";")
            self.take("++")
            self.take(var)
            self.take(")")
            return ("for", var, start, stop, self.block())
        name = self.take()
        op = self.take()
        if op not in ("=", "+="):
            raise SyntaxError(f"emitted code: expected '=' or '+=' after {name!r}, found {op!r}")
        e = self.expr()
        self.take(";")
        return ("assign", name, op, e)

    # expressions
    def expr(self):
        cond = self.binary(1)
        if self.peek() == "?":
            self.take()
            a = self.expr()
            self.take(":")
            b = self.expr()
            return ("cond", cond, a, b)
        return cond

    def binary(self, level: int):
        left = self.unary()
        while True:
            op = self.peek()
            prec = _PRECEDENCE.get(op)
            if prec is None or prec < level:
                return left
            self.take()
            left = ("bin", op, left, self.binary(prec + 1))

    def unary(self):
        if self.peek() in ("-", "!"):
            op = self.take()
            return ("un", op, self.unary())
        return self.postfix()

    def postfix(self):
        tok = self.take()
        if tok == "(":
            node = self.expr()
            self.take(")")
        elif re.fullmatch(r"\d.*", tok):
            node = ("num", tok)
        elif re.fullmatch(r"[A-Za-z_][\w.]*", tok):
            node = ("var", tok)
        else:
            raise SyntaxError(f"emitted code: unexpected {tok!r} (token {self.k - 1})")
        while self.peek() in ("(", "["):
            if self.take() == "(":
                args = []
                while self.peek() != ")":
                    args.append(self.expr())
                    if self.peek() == ",":
                        self.take()
                self.take(")")
                node = ("call", node, args)
            else:
                node = ("index", node, self.expr())
                self.take("]")
        return node


def parse(lines) -> list:
    """The statements of ``lines`` (the emitters' language) as a tree."""
    p = _Parser("\n".join(lines))
    return p.statements()


class _Printer:
    def __init__(self, vector: bool):
        self.vector = vector
        self.lines: list[str] = []
        self.masks = 0

    def ex(self, n) -> str:
        kind = n[0]
        if kind == "num":
            return n[1]
        if kind == "var":
            return n[1]
        if kind == "index":
            return f"{self.ex(n[1])}[{self.ex(n[2])}]"
        if kind == "call":
            return f"{self.ex(n[1])}({', '.join(self.ex(a) for a in n[2])})"
        if kind == "un":
            if n[1] == "-":
                return f"(-{self.ex(n[2])})"
            return f"_not({self.ex(n[2])})" if self.vector else f"(not {self.ex(n[2])})"
        if kind == "bin":
            op = n[1]
            if op in ("&&", "||"):
                op = ("&" if op == "&&" else "|") if self.vector else ("and" if op == "&&" else "or")
            return f"({self.ex(n[2])} {op} {self.ex(n[3])})"
        if kind == "cond":
            c, a, b = (self.ex(x) for x in n[1:])
            return f"dr.select({c}, {a}, {b})" if self.vector else f"({a} if {c} else {b})"
        raise SyntaxError(f"emitted code: unknown node {kind!r}")

    def emit(self, stmts, ind: str, mask: str | None, scope: set):
        for s in stmts:
            kind = s[0]
            if kind == "decl":
                scope.add(s[1])
                self.lines.append(f"{ind}{s[1]} = {self.ex(s[2])}")
            elif kind == "assign":
                _, name, op, e = s
                value = self.ex(e) if op == "=" else f"{name} + {self.ex(e)}"
                if mask is None or name in scope:
                    self.lines.append(f"{ind}{name} = {value}")
                else:
                    self.lines.append(f"{ind}{name} = dr.select({mask}, {value}, {name})")
            elif kind == "block":
                self.emit(s[1], ind, mask, scope)
            elif kind == "for":
                _, var, start, stop, body = s
                self.lines.append(f"{ind}for {var} in range({start}, {stop}):")
                n = len(self.lines)
                self.emit(body, ind + "    ", mask, scope)
                if len(self.lines) == n:
                    self.lines.append(f"{ind}    pass")
            elif kind == "if":
                self._if(self.ex(s[1]), s[2], s[3], ind, mask, scope)
            else:
                raise SyntaxError(f"emitted code: unknown statement {kind!r}")

    def _if(self, cond: str, then, other, ind, mask, scope):
        if not self.vector:
            self.lines.append(f"{ind}if {cond}:")
            n = len(self.lines)
            self.emit(then, ind + "    ", None, scope)
            if len(self.lines) == n:
                self.lines.append(f"{ind}    pass")
            if other:
                self.lines.append(f"{ind}else:")
                n = len(self.lines)
                self.emit(other, ind + "    ", None, scope)
                if len(self.lines) == n:
                    self.lines.append(f"{ind}    pass")
            return
        k = self.masks
        self.masks += 1
        c = f"_c{k}"
        self.lines.append(f"{ind}{c} = {cond}")
        m_then = c if mask is None else f"_m{k}t"
        if mask is not None:
            self.lines.append(f"{ind}{m_then} = {mask} & {c}")
        self.emit(then, ind, m_then, set())
        if other:
            m_else = f"_m{k}e"
            self.lines.append(f"{ind}{m_else} = _not({c})" if mask is None else f"{ind}{m_else} = {mask} & _not({c})")
            self.emit(other, ind, m_else, set())


def translate(lines, *, vector: bool, indent: str = "    ") -> list[str]:
    """Python lines (Dr.Jit) of the emitters' statements ``lines``; ``vector`` as in the module docstring."""
    p = _Printer(vector)
    p.emit(parse(lines), indent, None, set())
    return p.lines

