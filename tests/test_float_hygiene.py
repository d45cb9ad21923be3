"""No test compares the result of a library transcendental function exactly.

``np.exp``, ``np.sin``, ``np.tanh``... are not correctly rounded: numpy picks a SIMD kernel by CPU (AVX2, AVX-512),
and ``math.exp`` (the C library) may differ from both in the last bit, so ``x == np.exp(y)`` can hold on one
machine and fail on the next. Such comparisons take a tolerance of a few ulp (``pytest.approx(..., rel=...)``,
``np.testing.assert_allclose(..., rtol=...)``, ``np.testing.assert_array_max_ulp``), or compute both sides with the
one function the package uses. Exact equality stays where it is the point (same-seed rollouts, one env against a
vector env, byte-identical files, the same function on both sides): such a line ends with ``# exact: <reason>``.

:func:`exact_comparisons` reads every ``tests/*.py`` with :mod:`ast` (nothing is imported) and finds each ``==`` or
``!=`` comparison not against ``pytest.approx(...)`` and each call of ``assert_array_equal``, ``assert_equal``,
``array_equal``, ``array_equiv`` or ``equal`` (numpy's, ``torch.equal``) one of whose operands contains

- a call of a transcendental function (:data:`TRANSCENDENTAL`) of numpy, math, torch or scipy, under any import
  alias (``np.exp``, ``from math import exp``, ``scipy.special.expit``, ``torch.nn.functional.softplus``);
- a call of a function defined in the same module whose body contains such a call (directly or through another
  such function);
- or is a name assigned, in the same function or at module level, a value computed from either (through
  arithmetic, containers, subscripts and conversions such as ``float`` or ``np.asarray``, not through other calls).

Not seen: tensor methods (``t.exp()``), the ``**`` operator, values that come through other modules.
"""

from __future__ import annotations

import ast
import re
from dataclasses import dataclass
from pathlib import Path

TESTS = Path(__file__).resolve().parent

LIBRARIES = ("numpy", "math", "torch", "scipy")
"""Top-level modules whose functions of :data:`TRANSCENDENTAL` count."""
TRANSCENDENTAL = frozenset(
    "exp exp2 expm1 log log2 log10 log1p logaddexp logaddexp2 xlogy "
    "sin cos tan sinh cosh tanh arcsin arccos arctan arctan2 arcsinh arccosh arctanh "
    "asin acos atan atan2 asinh acosh atanh sinc "
    "sqrt cbrt rsqrt hypot power float_power pow "
    "erf erfc erfinv gamma lgamma digamma expit logit sigmoid softplus softmax log_softmax logsumexp".split()
)
"""Function names whose float results are not correctly rounded on every platform (``sqrt`` is, by IEEE 754, but
counts, as the square root of a rounded value is seldom the literal a test writes)."""
EXACT_CALLS = frozenset({"assert_array_equal", "assert_equal", "array_equal", "array_equiv", "equal"})
"""Functions that compare their arguments exactly (numpy's, ``numpy.testing``'s, ``torch.equal``)."""
ALLOW = re.compile(r"#\s*exact:\s*\S")
"""A line that ends with ``# exact: <reason>`` keeps its exact comparison."""


@dataclass(frozen=True)
class Finding:
    """One exact comparison of a transcendental result: where it is and its source line."""

    path: str
    line: int
    text: str

    def __str__(self) -> str:
        return f"{self.path}:{self.line}: {self.text}"


def _aliases(tree: ast.Module) -> dict[str, str]:
    """Local name -> the dotted name it stands for, from the module's imports (``np`` -> ``numpy``, ``exp`` ->
    ``math.exp``)."""
    names: dict[str, str] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                names[a.asname or a.name.split(".")[0]] = a.name if a.asname else a.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            for a in node.names:
                names[a.asname or a.name] = f"{node.module}.{a.name}"
    return names


def _dotted(node: ast.AST) -> str | None:
    """``a.b.c`` of a chain of attributes on a name, else None."""
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if not isinstance(node, ast.Name):
        return None
    return ".".join([node.id, *reversed(parts)])


class _Module:
    """The facts of one module the check needs: its import aliases, its tainted helpers and names."""

    def __init__(self, tree: ast.Module):
        self.aliases = _aliases(tree)
        functions: dict[str, list[ast.AST]] = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                functions.setdefault(node.name, []).append(node)
            elif isinstance(node, ast.Assign) and isinstance(node.value, ast.Lambda):
                for target in node.targets:
                    if isinstance(target, ast.Name):
                        functions.setdefault(target.id, []).append(node.value)
        scopes = [tree, *(n for n in ast.walk(tree) if isinstance(n, SCOPES))]
        self.helpers: set[str] = set()
        self.names: dict[int, set[str]] = {id(scope): set() for scope in scopes}
        """id of a scope (the module, a function) -> the names it assigns a transcendental value to"""
        changed = True
        while changed:  # helpers calling helpers; names assigned from names
            changed = False
            for name, bodies in functions.items():
                if name not in self.helpers and any(self.calls(b) for b in bodies):
                    self.helpers.add(name)
                    changed = True
            for scope in scopes:
                tainted = self.names[id(scope)]
                for node in _own_nodes(scope):
                    for target, value in _assignments(node):
                        if value is not None and self.value(value, tainted | self.names[id(tree)]):
                            new = {n.id for n in ast.walk(target) if isinstance(n, ast.Name)} - tainted
                            if new:
                                tainted |= new
                                changed = True

    def transcendental(self, call: ast.Call) -> bool:
        """A call of a function of :data:`TRANSCENDENTAL` of one of :data:`LIBRARIES`."""
        dotted = _dotted(call.func)
        if dotted is None:
            return False
        head, _, rest = dotted.partition(".")
        full = ".".join(filter(None, [self.aliases.get(head, head), rest]))
        return "." in full and full.split(".")[0] in LIBRARIES and full.rsplit(".", 1)[-1] in TRANSCENDENTAL

    def _source(self, call: ast.Call) -> bool:
        """A transcendental call or a call of one of the module's tainted helpers."""
        return self.transcendental(call) or (isinstance(call.func, ast.Name) and call.func.id in self.helpers)

    def calls(self, node: ast.AST) -> bool:
        """``node`` contains a transcendental call or a call of a tainted helper."""
        return any(isinstance(n, ast.Call) and self._source(n) for n in ast.walk(node))

    def value(self, node: ast.AST, names: set[str]) -> bool:
        """``node``'s value is a transcendental result: such a call or one of ``names``, through arithmetic,
        containers, subscripts, conversions (``float``, ``np.asarray``, ``.tolist()``...), not other calls."""
        if isinstance(node, ast.Name):
            return node.id in names
        if isinstance(node, ast.Call):
            if self._source(node):
                return True
            name = (_dotted(node.func) or "").rsplit(".", 1)[-1] or getattr(node.func, "attr", "")
            if name not in CONVERSIONS:
                return False
            inner = [*node.args, *(k.value for k in node.keywords)]
            if isinstance(node.func, ast.Attribute) and (_dotted(node.func) is None or name in METHODS):
                inner.append(node.func.value)  # x.tolist(), (a * b).astype(float)
            return any(self.value(a, names) for a in inner)
        if isinstance(node, ast.Compare | ast.Lambda | ast.Constant):
            return False
        if isinstance(node, ast.ListComp | ast.SetComp | ast.GeneratorExp):
            return self.value(node.elt, names)
        return any(self.value(child, names) for child in ast.iter_child_nodes(node) if isinstance(child, ast.expr))

    def tainted(self, node: ast.AST, names: set[str]) -> bool:
        """A comparison's operand to flag: it contains a transcendental or helper call, or its value is one of
        the scope's tainted ``names``."""
        return self.calls(node) or self.value(node, names)


SCOPES = ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda
CONVERSIONS = frozenset(
    "float float32 float64 asarray array asanyarray atleast_1d list tuple tolist item astype copy ravel reshape "
    "flatten squeeze stack concatenate hstack vstack full full_like".split()
)
"""Calls whose result carries their arguments' values (a transcendental result stays one through them)."""
METHODS = frozenset("tolist item astype copy ravel reshape flatten squeeze".split())
"""Of :data:`CONVERSIONS`, the array methods (the value is the object they are called on)."""


def _own_nodes(scope: ast.AST) -> list[ast.AST]:
    """The nodes of ``scope`` (the module or a function) outside the functions it defines."""
    out: list[ast.AST] = []
    todo = list(ast.iter_child_nodes(scope))
    while todo:
        node = todo.pop()
        out.append(node)
        if not isinstance(node, SCOPES):
            todo.extend(ast.iter_child_nodes(node))
    return out


def _assignments(node: ast.AST) -> list[tuple[ast.AST, ast.AST | None]]:
    if isinstance(node, ast.Assign):
        return [(t, node.value) for t in node.targets]
    if isinstance(node, ast.AnnAssign | ast.AugAssign | ast.NamedExpr):
        return [(node.target, node.value)]
    if isinstance(node, ast.For | ast.comprehension):
        return [(node.target, node.iter)]
    return []


def _is_approx(node: ast.AST) -> bool:
    return isinstance(node, ast.Call) and (_dotted(node.func) or "").rsplit(".", 1)[-1] == "approx"


def _scopes(tree: ast.Module) -> list[tuple[ast.AST, ast.AST]]:
    """``(node, innermost enclosing scope)`` for every node of the module."""
    out: list[tuple[ast.AST, ast.AST]] = []

    def visit(node: ast.AST, scope: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            out.append((child, scope))
            visit(child, child if isinstance(child, SCOPES) else scope)

    visit(tree, tree)
    return out


def exact_comparisons(source: str, path: str = "<source>") -> list[Finding]:
    """The exact comparisons of transcendental results in the module ``source`` (module docstring), without those
    on a line that ends with ``# exact: <reason>``."""
    tree = ast.parse(source, filename=path)
    module = _Module(tree)
    lines = source.splitlines()
    found: list[Finding] = []
    for node, scope in _scopes(tree):
        names = module.names.get(id(scope), set()) | module.names.get(id(tree), set())
        operands: list[ast.AST] = []
        if isinstance(node, ast.Compare) and any(isinstance(op, ast.Eq | ast.NotEq) for op in node.ops):
            sides = [node.left, *node.comparators]
            if not any(_is_approx(s) for s in sides):
                operands = sides
        elif isinstance(node, ast.Call) and (_dotted(node.func) or "").rsplit(".", 1)[-1] in EXACT_CALLS:
            operands = [*node.args, *(k.value for k in node.keywords)]
        if not any(module.tainted(o, names) for o in operands):
            continue
        last = lines[node.end_lineno - 1] if node.end_lineno else lines[node.lineno - 1]
        if ALLOW.search(lines[node.lineno - 1]) or ALLOW.search(last):
            continue
        found.append(Finding(path, node.lineno, lines[node.lineno - 1].strip()))
    return sorted(set(found), key=lambda f: (f.path, f.line))


# ---- the check -------------------------------------------------------------------------------------------------
def test_no_test_compares_a_transcendental_result_exactly():
    found = [f for path in sorted(TESTS.glob("*.py")) for f in exact_comparisons(path.read_text(), path.name)]
    assert not found, "exact comparisons of transcendental results (use a few-ulp tolerance, or end the line " + (
        "with '# exact: <reason>'):\n" + "\n".join(map(str, found))
    )


# ---- the checker itself ----------------------------------------------------------------------------------------
def _lines(source: str) -> list[int]:
    return [f.line for f in exact_comparisons(source)]


def test_the_checker_flags_a_direct_exact_comparison():
    assert _lines("import numpy as np\nx = 1.0\nassert x == np.exp(1)\n") == [3]
    assert _lines("import numpy as np\nassert 2.0 * np.exp(-1.0) != 1\n") == [2]
    assert _lines("import math\nfrom math import exp\nassert 1 == exp(2) or 1 == math.tanh(3)\n") == [3]
    assert _lines("import numpy\nnumpy.testing.assert_array_equal(a, [numpy.sin(1)])\n") == [2]
    assert _lines("from scipy import special\nassert x == special.expit(0.3)\n") == [2]
    assert _lines("import torch.nn.functional as F\nassert x == F.softplus(t)\n") == [2]
    assert _lines("import torch\nassert torch.equal(y, torch.tanh(t))\n") == [2]


def test_the_checker_follows_helpers_and_names():
    helper = "import numpy as np\n\ndef _lag(dt, tau):\n    return 1 - np.exp(-dt / tau)\n\n"
    assert _lines(helper + "def test():\n    assert alpha == _lag(0.01, 0.03)\n") == [7]
    twice = helper + "def _twice(x):\n    return 2 * _lag(x, 1)\n\nassert y == _twice(3)\n"
    assert _lines(twice) == [9]
    local = "import math\n\ndef test():\n    expected = 2 * math.exp(-1)\n    assert value == expected\n"
    assert _lines(local) == [5]
    assert _lines("import numpy as np\nfrom numpy.testing import assert_equal\nassert_equal(f(np.log(2)), 1)\n") == [3]


def test_the_checker_passes_tolerances_exact_lines_and_other_comparisons():
    assert _lines("import numpy as np\nimport pytest\nassert x == pytest.approx(np.exp(1))\n") == []
    assert _lines("import numpy as np\nnp.testing.assert_allclose(x, np.exp(1), rtol=1e-15)\n") == []
    assert _lines("import numpy as np\nassert x == np.exp(1)  # exact: the same np.exp call on both sides\n") == []
    assert _lines("import numpy as np\nassert np.sum(x) == 3 and np.abs(y) == 1\n") == []  # not transcendental
    assert _lines("import numpy as np\nassert x < np.exp(1) and x is not None\n") == []  # not == / !=
    assert _lines("def exp(x):\n    return x\n\nassert exp(1) == 1\n") == []  # the module's own exp
    assert _lines("import numpy as np\n\ndef f():\n    e = np.exp(1)\n\ndef g():\n    assert e == 1\n") == []
