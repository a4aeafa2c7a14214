"""Layering (STYLE.md habit 1), held by parsing imports with ``ast``.

foundation <- physics (equations, no I/O) <- model (components) <- sim (kernel,
engine, batch) <- inputs (scenario, vehicle, cycle and map files) <- analysis <-
runs <- studies <- pipeline <- output <- cli: every module of evsim is in one of
:data:`LAYERS` and imports only its own layer and those below, with no cycle.
Imports inside functions count (a lazy import is still a dependency) and must say
why they are lazy; imports under ``if TYPE_CHECKING:`` are annotations only and
count only where a rule says so.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[2] / "evsim"


@dataclass(frozen=True)
class Imp:
    module: str  # absolute module name
    names: tuple[str, ...]  # names taken from it ("" for ``import x``)
    type_checking: bool
    line: int


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def imports(path: Path) -> list[Imp]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    guarded: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for child in node.body:
                guarded.update(id(n) for n in ast.walk(child))
    package = (
        _module_name(path).rsplit(".", 1)[0] if path.name != "__init__.py" else _module_name(path)
    )
    out: list[Imp] = []
    for node in ast.walk(tree):
        tc = id(node) in guarded
        if isinstance(node, ast.Import):
            out.extend(Imp(a.name, ("",), tc, node.lineno) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join([*base, node.module] if node.module else base)
            else:
                mod = node.module or ""
            names = tuple(a.name for a in node.names)
            out.append(Imp(mod, names, tc, node.lineno))
            # ``from evsim import physics`` imports the sub-module evsim.physics
            for n in names:
                if mod == "evsim" or mod.startswith("evsim."):
                    sub = f"{mod}.{n}"
                    if (PKG.parent / Path(*sub.split("."))).with_suffix(".py").exists() or (
                        PKG.parent / Path(*sub.split("."))
                    ).is_dir():
                        out.append(Imp(sub, ("",), tc, node.lineno))
    return out


def evsim_imports(path: Path, *, include_type_checking: bool = False) -> list[Imp]:
    return [
        i
        for i in imports(path)
        if (i.module == "evsim" or i.module.startswith("evsim."))
        and (include_type_checking or not i.type_checking)
    ]


def under(module: str, *prefixes: str) -> bool:
    return any(module == p or module.startswith(p + ".") for p in prefixes)


def files(*rel: str) -> list[Path]:
    out: list[Path] = []
    for r in rel:
        p = PKG / r
        out.extend(sorted(p.glob("*.py")) if p.is_dir() else [p])
    return out


def ids(paths: list[Path]) -> list[str]:
    return [str(p.relative_to(PKG.parent)) for p in paths]


PHYSICS = files("physics")
OUTPUT = files("output")
ALL = sorted(PKG.rglob("*.py"))

#: The layers, bottom up: a module may import modules of its own layer (no cycle, see
#: test_no_import_cycle) and of the layers below it, never above.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("evsim", "evsim.constants", "evsim.errors", "evsim.jsonutil", "evsim.resources"),
    ("evsim.physics",),
    ("evsim.model",),
    ("evsim.sim",),
    ("evsim.inputs",),
    ("evsim.analysis",),
    ("evsim.runs",),
    ("evsim.studies",),
    ("evsim.pipeline",),
    ("evsim.output", "evsim.calibrate"),
    ("evsim.cli", "evsim.__main__"),
)


def layer(module: str) -> int:
    """The rank of a module: the layer whose longest prefix names it."""
    best, rank = -1, -1
    for i, names in enumerate(LAYERS):
        for n in names:
            if (module == n or module.startswith(n + ".")) and len(n) > best:
                best, rank = len(n), i
    assert rank >= 0, f"{module} is in no layer: add it to LAYERS"
    return rank


IO_MODULES = {
    "os",
    "io",
    "sys",
    "pathlib",
    "json",
    "tomllib",
    "csv",
    "shutil",
    "subprocess",
    "tempfile",
    "logging",
    "pickle",
    "polars",
    "pyarrow",
    "rerun",
    "matplotlib",
    "jinja2",
    "typst",
}
HEAVY = ("rerun", "matplotlib", "jinja2", "typst")


def test_the_layers_exist():
    assert {p.stem for p in PHYSICS} >= {"road_load", "drivetrain", "motor", "battery"}
    for pkg in ("physics", "model", "sim", "inputs", "analysis", "runs", "studies", "output"):
        init = PKG / pkg / "__init__.py"
        assert init.exists(), pkg
        doc = ast.get_docstring(ast.parse(init.read_text(encoding="utf-8")))
        assert doc, f"{pkg}/__init__.py must say what lives there"
        assert "import" in doc.lower(), f"{pkg}/__init__.py must say what it may import"


@pytest.mark.parametrize("path", ALL, ids=ids(ALL))
def test_every_module_is_in_a_layer_and_imports_only_downwards(path):
    name = _module_name(path)
    rank = layer(name)
    bad = [
        (i.module, i.line)
        for i in evsim_imports(path, include_type_checking=True)
        if layer(i.module) > rank
    ]
    assert not bad, f"{name} (layer {rank}) imports from above: {bad}"


def _graph() -> dict[str, set[str]]:
    names = {_module_name(p) for p in ALL}
    g: dict[str, set[str]] = {}
    for p in ALL:
        deps = set()
        for i in evsim_imports(p):
            m = i.module
            while m not in names and "." in m:
                m = m.rsplit(".", 1)[0]
            if m in names and m != _module_name(p) and m != "evsim":
                deps.add(m)
        g[_module_name(p)] = deps
    return g


def test_no_import_cycle():
    """Among every module, function-level imports included (only TYPE_CHECKING ones are not)."""
    g = _graph()
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> None:
        state[n] = 1
        stack.append(n)
        for d in sorted(g[n]):
            if state.get(d) == 1:
                cycle = [*stack[stack.index(d) :], d]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if d not in state:
                visit(d)
        stack.pop()
        state[n] = 2

    for n in sorted(g):
        if n not in state:
            visit(n)
    assert len(g) > 30  # the walk saw the package


def _function_imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = []
    for fn in ast.walk(tree):
        if isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
            for node in ast.walk(fn):
                if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("evsim"):
                    out.append((node.lineno, node.module or ""))
                elif isinstance(node, ast.Import) and any(
                    a.name.startswith("evsim") for a in node.names
                ):
                    out.append((node.lineno, node.names[0].name))
    return out


@pytest.mark.parametrize("path", ALL, ids=ids(ALL))
def test_imports_inside_functions_say_why(path):
    """An evsim import inside a function is a lazy one for start-up time, and says so.

    The command line imports what a command needs when it runs; everything else
    imports at the top. A comment with "lazy" on the line before the block of
    imports (or on the import's own line) marks it.
    """
    lines = path.read_text(encoding="utf-8").splitlines()
    bad = []
    for lineno, module in _function_imports(path):
        first = lineno - 1  # the import's line, then back over the block of imports it is in
        while first > 0 and lines[first - 1].strip().startswith(("from ", "import ")):
            first -= 1
        window = " ".join(lines[max(0, first - 1) : lineno]).lower()
        if "lazy" not in window:
            bad.append((lineno, module))
    assert not bad, f"{path.name}: evsim imports inside functions without a 'lazy' reason: {bad}"


@pytest.mark.parametrize("path", OUTPUT, ids=ids(OUTPUT))
def test_outputs_never_recompute_physics(path):
    # outputs read results: no physics, no components, no engine functions; the engine's
    # display constants are allowed, and result types only for annotations
    constants = {"MODE_NAMES", "ENERGY_KINDS"}
    bad = []
    for i in evsim_imports(path):
        if under(
            i.module,
            "evsim.physics",
            "evsim.model.components",
            "evsim.analysis.performance",
            "evsim.analysis.check",
        ):
            bad.append((i.module, i.line))
        elif i.module == "evsim.sim.engine" and not set(i.names) <= constants:
            bad.append((i.module, i.names, i.line))
        elif under(i.module, "evsim.runs.runner", "evsim.cli", "evsim.inputs.scenario"):
            bad.append((i.module, i.line))
    assert not bad, f"{path.name} imports {bad}"


@pytest.mark.parametrize("path", ALL, ids=ids(ALL))
def test_heavy_libraries_only_in_outputs(path):
    name = _module_name(path)
    if under(name, "evsim.output"):
        return
    bad = [(i.module, i.line) for i in imports(path) if i.module.split(".")[0] in HEAVY]
    assert not bad, f"{name} imports {bad}; plotting, recording and reporting live in evsim.output"


def test_the_rules_see_real_imports():
    # guard against a parser that finds nothing (every rule would pass vacuously)
    kernel = {i.module for i in evsim_imports(PKG / "sim" / "kernel.py")}
    assert {"evsim.model.components", "evsim.physics.road_load", "evsim.physics.battery"} <= kernel
    tables = evsim_imports(PKG / "output" / "tables.py", include_type_checking=True)
    assert any(i.module == "evsim.runs.results" and i.type_checking for i in tables)


def test_the_import_graph_in_docs_is_current():
    """docs/architecture.md draws the graph the code has (tools/import_graph.py --check)."""
    import subprocess
    import sys

    tool = PKG.parent / "tools" / "import_graph.py"
    out = subprocess.run(
        [sys.executable, str(tool), "--check"], capture_output=True, text=True, check=False
    )
    assert out.returncode == 0, out.stdout + out.stderr
