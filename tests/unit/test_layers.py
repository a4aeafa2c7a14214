"""Layering (STYLE.md habit 1), held by parsing imports with ``ast``.

physics (pure numpy functions, no I/O) <- components <- engine <- inputs
(scenario, cycles, vehicle files) and outputs <- cli. Imports inside functions
count (a lazy import is still a dependency); imports under ``if TYPE_CHECKING:``
are annotations only and count only where a rule says so.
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
INPUTS = [p for p in files("scenario.py", "cycles.py", "vehicle.py", "motor_maps.py", "spec.py")]
ANALYSES = files("check.py", "performance.py", "claims.py", "runner.py")
ALL = sorted(PKG.rglob("*.py"))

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
    assert (PKG / "components.py").exists()
    assert (PKG / "engine.py").exists()


# --------------------------------------------------------------------------- physics


@pytest.mark.parametrize("path", PHYSICS, ids=ids(PHYSICS))
def test_physics_imports_only_physics_constants_errors(path):
    bad = [
        (i.module, i.line)
        for i in evsim_imports(path, include_type_checking=True)
        if not under(i.module, "evsim.physics", "evsim.constants", "evsim.errors")
    ]
    assert not bad, f"{path.name} imports {bad}"


@pytest.mark.parametrize("path", PHYSICS, ids=ids(PHYSICS))
def test_physics_does_no_io(path):
    bad = [(i.module, i.line) for i in imports(path) if i.module.split(".")[0] in IO_MODULES]
    assert not bad, f"{path.name} imports I/O modules {bad}"
    tree = ast.parse(path.read_text(encoding="utf-8"))
    calls = [
        (n.func.id, n.lineno)
        for n in ast.walk(tree)
        if isinstance(n, ast.Call)
        and isinstance(n.func, ast.Name)
        and n.func.id in ("open", "print", "input")
    ]
    assert not calls, f"{path.name} does I/O: {calls}"


# --------------------------------------------------------------------------- components, engine


def test_components_sit_on_physics_only():
    bad = [
        (i.module, i.line)
        for i in evsim_imports(PKG / "components.py", include_type_checking=True)
        if not under(i.module, "evsim.physics", "evsim.constants", "evsim.errors")
    ]
    assert not bad, f"components.py imports {bad}"


def test_engine_sits_on_components_and_physics_only():
    allowed = (
        "evsim.components",
        "evsim.physics",
        "evsim.constants",
        "evsim.errors",
        "evsim.compiled",
    )
    bad = [
        (i.module, i.line)
        for i in evsim_imports(PKG / "engine.py")
        if not under(i.module, *allowed)
    ]
    assert not bad, f"engine.py imports {bad} (scenario, runner, output and cli sit above it)"


def test_the_compiled_kernel_sits_below_the_engine():
    """evsim.compiled is the engine's kernel: components and constants, nothing above."""
    bad = [
        (i.module, i.line)
        for i in evsim_imports(PKG / "compiled.py", include_type_checking=True)
        if not under(i.module, "evsim.components", "evsim.constants")
    ]
    assert not bad, f"compiled.py imports {bad}"


# --------------------------------------------------------------------------- inputs, analyses, outputs


@pytest.mark.parametrize("path", INPUTS, ids=ids(INPUTS))
def test_inputs_do_not_import_orchestrator_outputs_or_cli(path):
    bad = [
        (i.module, i.line)
        for i in evsim_imports(path)
        if under(i.module, "evsim.runner", "evsim.output", "evsim.cli")
    ]
    assert not bad, f"{path.name} imports {bad}"


@pytest.mark.parametrize("path", ANALYSES, ids=ids(ANALYSES))
def test_analyses_and_orchestrator_do_not_import_outputs_or_cli(path):
    bad = [
        (i.module, i.line)
        for i in evsim_imports(path)
        if under(i.module, "evsim.output", "evsim.cli")
    ]
    assert not bad, (
        f"{path.name} imports {bad}: outputs read results, the orchestrator never writes"
    )


@pytest.mark.parametrize("path", OUTPUT, ids=ids(OUTPUT))
def test_outputs_never_recompute_physics(path):
    # outputs read results: no physics, no components, no engine functions; the engine's
    # display constants are allowed, and result types only for annotations
    constants = {"MODE_NAMES", "ENERGY_KINDS"}
    bad = []
    for i in evsim_imports(path):
        if under(i.module, "evsim.physics", "evsim.components", "evsim.performance", "evsim.check"):
            bad.append((i.module, i.line))
        elif i.module == "evsim.engine" and not set(i.names) <= constants:
            bad.append((i.module, i.names, i.line))
        elif under(i.module, "evsim.runner", "evsim.cli", "evsim.scenario"):
            bad.append((i.module, i.line))
    assert not bad, f"{path.name} imports {bad}"


@pytest.mark.parametrize("path", ALL, ids=ids(ALL))
def test_only_the_cli_is_on_top(path):
    name = _module_name(path)
    for i in evsim_imports(path, include_type_checking=True):
        if under(i.module, "evsim.cli"):
            assert name == "evsim.__main__", f"{name} imports the CLI (line {i.line})"
        if under(i.module, "evsim.output"):
            assert under(name, "evsim.output", "evsim.cli"), f"{name} imports {i.module}"


@pytest.mark.parametrize("path", ALL, ids=ids(ALL))
def test_heavy_libraries_only_in_outputs(path):
    name = _module_name(path)
    if under(name, "evsim.output"):
        return
    bad = [(i.module, i.line) for i in imports(path) if i.module.split(".")[0] in HEAVY]
    assert not bad, f"{name} imports {bad}; plotting, recording and reporting live in evsim.output"


def test_the_rules_see_real_imports():
    # guard against a parser that finds nothing (every rule would pass vacuously)
    eng = {i.module for i in evsim_imports(PKG / "engine.py")}
    assert {"evsim.components", "evsim.physics.battery"} <= eng
    tables = evsim_imports(PKG / "output" / "tables.py", include_type_checking=True)
    assert any(i.module == "evsim.runner" and i.type_checking for i in tables)
