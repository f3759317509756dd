"""Every Sphinx cross-reference in a docstring names something that exists.

A reference (a role ``func``, ``class``, ``meth``, ``mod``, ``attr``, ``data``, ``exc``,
``obj`` or ``const`` with a target in backquotes) is resolved the way Sphinx's Python
domain looks it up: as written
(an absolute dotted name), then inside the docstring's own module, then inside the class
the docstring belongs to (and the classes around it). A reference that resolves nowhere
(a module renamed, a function moved) fails with its file, line and target, so a move
cannot leave the documentation pointing at nothing. Docstrings are read from the source
(ast); the targets are checked by importing them.
"""

from __future__ import annotations

import ast
import builtins
import dataclasses
import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

#: The packages whose docstrings are checked.
PACKAGES = ("pipeline", "analysis", "tests")

#: References known to be broken in files another change is rewriting right now, each
#: with the reason; an entry that no longer matches a broken reference fails the test, so
#: the list cannot outlive its cause.
PENDING: dict[tuple[str, str], str] = {}

#: A role and its target: :func:`name`, :class:`~a.b.C`, :meth:`title <a.b.C.m>`.
REFERENCE = re.compile(r":(mod|func|class|meth|data|attr|exc|obj|const):`([^`]+)`")


@dataclasses.dataclass(frozen=True)
class Reference:
    path: Path
    line: int
    role: str
    target: str
    module: str
    scopes: tuple[str, ...]  # the enclosing classes, outermost first

    def __str__(self) -> str:
        return f"{self.path.relative_to(ROOT)}:{self.line}: :{self.role}:`{self.target}`"



def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _target(text: str) -> str:
    """The dotted name a reference's text points at (its title and ~ or . prefix dropped)."""
    explicit = re.fullmatch(r".*<(.+)>", text.strip(), flags=re.S)
    name = (explicit.group(1) if explicit else text).strip()
    name = name.lstrip("~!").lstrip(".")
    return name.removesuffix("()")


def references(path: Path, module: str | None = None) -> list[Reference]:
    """Every reference in the docstrings of ``path`` (module, classes, functions);
    ``module`` is its dotted name (by default from its place in the tree)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    module = module or _module_name(path)
    found: list[Reference] = []

    def visit(node: ast.AST, scopes: tuple[str, ...]) -> None:
        body = getattr(node, "body", None)
        if isinstance(body, list) and body and isinstance(body[0], ast.Expr) \
                and isinstance(body[0].value, ast.Constant) and isinstance(body[0].value.value, str):
            doc = body[0].value
            for match in REFERENCE.finditer(doc.value):
                line = doc.lineno + doc.value.count("\n", 0, match.start())
                found.append(Reference(path=path, line=line, role=match.group(1), target=_target(match.group(2)),
                                       module=module, scopes=scopes))
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.ClassDef):
                visit(child, (*scopes, child.name))
            elif isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                visit(child, scopes)

    visit(tree, ())
    return found


def _has(owner: object, name: str) -> tuple[bool, object]:
    """Whether ``owner`` has ``name``: an attribute, or a field or annotation of a class
    (a dataclass field without a default is no class attribute)."""
    if hasattr(owner, name):
        return True, getattr(owner, name)
    if isinstance(owner, type):
        for klass in owner.__mro__:
            if name in getattr(klass, "__annotations__", {}):
                return True, None
        if dataclasses.is_dataclass(owner) and name in {f.name for f in dataclasses.fields(owner)}:
            return True, None
    return False, None


def resolves(dotted: str) -> bool:
    """Whether an absolute dotted name is a module or an attribute path inside one."""
    parts = dotted.split(".")
    for split in range(len(parts), 0, -1):
        try:
            obj: object = importlib.import_module(".".join(parts[:split]))
        except ImportError:
            continue
        for name in parts[split:]:
            ok, obj = _has(obj, name)
            if not ok:
                return False
            if obj is None and name != parts[-1]:
                return False
        return True
    return False


def resolve(ref: Reference) -> bool:
    """Sphinx's order: as written, in the docstring's module, in its enclosing classes."""
    if ref.role != "mod" and "." not in ref.target and hasattr(builtins, ref.target):
        return True
    candidates = [ref.target]
    if ref.role != "mod":
        candidates += [f"{ref.module}.{'.'.join(ref.scopes[:depth] + (ref.target,))}"
                       for depth in range(len(ref.scopes), -1, -1)]
    return any(resolves(candidate) for candidate in candidates)


def _all_references() -> list[Reference]:
    return [ref for package in PACKAGES for path in sorted((ROOT / package).rglob("*.py"))
            for ref in references(path)]


def test_every_docstring_reference_resolves():
    refs = _all_references()
    assert len(refs) > 100, "the reader found almost no references: is the pattern broken?"
    broken = [ref for ref in refs if not resolve(ref)]
    pending = {(str(ref.path.relative_to(ROOT)), ref.target) for ref in broken} & set(PENDING)
    unexpected = [str(ref) for ref in broken if (str(ref.path.relative_to(ROOT)), ref.target) not in pending]
    assert not unexpected, "docstring references that resolve nowhere:\n" + "\n".join(unexpected)
    stale = sorted(set(PENDING) - pending)
    assert not stale, f"PENDING names references that are fixed or gone (remove them): {stale}"


@pytest.mark.parametrize(("role", "target", "expected"), [
    ("func", "execute_study", True),                     # in its own module
    ("meth", "Store.scan", True),                        # a class of its module
    ("class", "pipeline.io.store.Store", True),          # absolute
    ("mod", "pipeline.io", True),
    ("func", "pipeline.io.store.no_such_function", False),
    ("mod", "pipeline.no_such_layer", False),
    ("class", "NoSuchClass", False),
])
def test_the_resolver_tells_a_target_from_a_missing_one(role, target, expected):
    """The checker itself: names that exist resolve, names that do not fail."""
    module = "pipeline.io.store" if target.startswith("Store") else "pipeline.study.result"
    ref = Reference(path=ROOT / "x.py", line=1, role=role, target=target, module=module, scopes=())
    assert resolve(ref) is expected


def test_a_reference_is_read_with_its_title_and_prefix_dropped(tmp_path):
    source = tmp_path / "mod.py"
    source.write_text('"""See :func:`~pipeline.study.result.build_study` and\n'
                      ':meth:`the scan <pipeline.io.store.Store.scan>`."""\n\n\n'
                      'class A:\n    def f(self):\n        """Calls :meth:`g`."""\n')
    refs = [(r.role, r.target, r.line, r.scopes) for r in references(source, module="mod")]
    assert refs == [("func", "pipeline.study.result.build_study", 1, ()),
                    ("meth", "pipeline.io.store.Store.scan", 2, ()), ("meth", "g", 7, ("A",))]
