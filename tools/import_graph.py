"""Draw evsim's import graph: the layers, the sub-packages and what imports what.

    python tools/import_graph.py            # rewrite docs/architecture.md's graph and docs/import-graph.svg
    python tools/import_graph.py --check    # exit 1 if the graph in docs/ is out of date or has a cycle

The graph is read from the source with ``ast`` (every import, those inside
functions included; ``if TYPE_CHECKING:`` imports are annotations and left out),
as ``tests/unit/test_layers.py`` reads it. Nodes are the sub-packages and the
top-level modules; an edge ``a --> b`` says that some module of ``a`` imports
one of ``b``, labelled with how many imports do. A cycle is an error.
"""

from __future__ import annotations

import argparse
import ast
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "evsim"
DOC = ROOT / "docs" / "architecture.md"
SVG = ROOT / "docs" / "import-graph.svg"
BEGIN, END = "<!-- import-graph:begin -->", "<!-- import-graph:end -->"

#: bottom up, as tests/unit/test_layers.py's LAYERS
LAYERS: tuple[tuple[str, ...], ...] = (
    ("constants", "errors", "jsonutil", "resources"),
    ("physics",),
    ("model",),
    ("sim",),
    ("inputs",),
    ("analysis",),
    ("runs",),
    ("studies",),
    ("pipeline",),
    ("output", "calibrate"),
    ("cli", "__main__"),
)


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def node_of(module: str) -> str | None:
    """The graph node of a module: its sub-package, or itself at the top (``evsim`` itself: none)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def _type_checking_nodes(tree: ast.AST) -> set[int]:
    out: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for child in node.body:
                out.update(id(n) for n in ast.walk(child))
    return out


def module_imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    skip = _type_checking_nodes(tree)
    me = module_name(path)
    package = me if path.name == "__init__.py" else me.rsplit(".", 1)[0]
    out = []
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names if a.name.split(".")[0] == "evsim"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                mod = ".".join([*base, node.module] if node.module else base)
            else:
                mod = node.module or ""
            if mod.split(".")[0] != "evsim":
                continue
            out.append(mod)
            if mod == "evsim":  # ``from evsim import physics`` names a sub-package
                out += [f"evsim.{a.name}" for a in node.names if (PKG / a.name).exists()]
    return out


def graph() -> tuple[dict[tuple[str, str], int], dict[str, list[str]]]:
    """(edges between nodes with their import counts, modules by node)."""
    edges: dict[tuple[str, str], int] = defaultdict(int)
    members: dict[str, list[str]] = defaultdict(list)
    for path in sorted(PKG.rglob("*.py")):
        me = module_name(path)
        src = node_of(me)
        if src is None:
            continue
        members[src].append(me)
        for mod in module_imports(path):
            dst = node_of(mod)
            if dst is not None and dst != src:
                edges[(src, dst)] += 1
    return dict(edges), dict(members)


def find_cycle(edges: dict[tuple[str, str], int]) -> list[str] | None:
    succ: dict[str, list[str]] = defaultdict(list)
    for a, b in edges:
        succ[a].append(b)
    state: dict[str, int] = {}

    def visit(n: str, stack: list[str]) -> list[str] | None:
        state[n] = 1
        for d in sorted(succ[n]):
            if state.get(d) == 1:
                return [*stack[stack.index(d) :], d] if d in stack else [n, d]
            if d not in state and (c := visit(d, [*stack, d])):
                return c
        state[n] = 2
        return None

    for n in sorted(succ):
        if n not in state and (c := visit(n, [n])):
            return c
    return None


def mermaid(edges: dict[tuple[str, str], int], members: dict[str, list[str]]) -> str:
    lines = ["```mermaid", "flowchart BT"]
    for i, layer in enumerate(LAYERS):
        present = [n for n in layer if n in members]
        lines.append(f'  subgraph L{i}["layer {i}"]')
        lines += [f'    {n}["{n}<br/>{len(members[n])} module(s)"]' for n in present]
        lines.append("  end")
    for (a, b), count in sorted(edges.items()):
        lines.append(f"  {a} -->|{count}| {b}")
    lines.append("```")
    return "\n".join(lines)


def draw_svg(edges: dict[tuple[str, str], int], members: dict[str, list[str]], path: Path) -> None:
    import matplotlib

    matplotlib.use("svg")
    import matplotlib.pyplot as plt

    matplotlib.rcParams["svg.hashsalt"] = "evsim-import-graph"  # reproducible ids
    pos: dict[str, tuple[float, float]] = {}
    for y, layer in enumerate(LAYERS):
        present = [n for n in layer if n in members]
        for j, n in enumerate(present):
            x = (j + 1) / (len(present) + 1)
            if len(present) == 1:  # zig-zag the single-package layers so the arrows part
                x += 0.17 if y % 2 else -0.17
            pos[n] = (x, float(y))
    fig, ax = plt.subplots(figsize=(7.5, 9.0))
    for (a, b), count in sorted(edges.items()):
        (xa, ya), (xb, yb) = pos[a], pos[b]
        ax.annotate(
            "",
            xy=(xb, yb + 0.18),
            xytext=(xa, ya - 0.18),
            arrowprops={
                "arrowstyle": "-|>",
                "color": "0.45",
                "lw": 0.6 + 0.15 * min(count, 10),
                "connectionstyle": "arc3,rad=0.12",
                "shrinkA": 2,
                "shrinkB": 2,
            },
        )
    for n, (x, y) in pos.items():
        ax.text(
            x,
            y,
            f"{n}\n{len(members[n])} module(s)",
            ha="center",
            va="center",
            fontsize=9,
            bbox={"boxstyle": "round,pad=0.35", "fc": "#e8f0fb", "ec": "#3567a8"},
        )
    for y in range(len(LAYERS)):
        ax.text(-0.02, y, f"layer {y}", ha="right", va="center", fontsize=8, color="0.4")
    ax.set_xlim(-0.15, 1.05)
    ax.set_ylim(-0.6, len(LAYERS) - 0.4)
    ax.axis("off")
    ax.set_title("evsim: imports point down only (an arrow: some module of A imports one of B)")
    fig.tight_layout()
    fig.savefig(path, metadata={"Date": None, "Creator": "tools/import_graph.py"})
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="fail if docs/ is out of date")
    args = ap.parse_args(argv)
    edges, members = graph()
    cycle = find_cycle(edges)
    if cycle:
        print("import cycle between sub-packages: " + " -> ".join(cycle), file=sys.stderr)
        return 1
    block = f"{BEGIN}\n{mermaid(edges, members)}\n{END}"
    text = DOC.read_text(encoding="utf-8")
    a, b = text.index(BEGIN), text.index(END) + len(END)
    new = text[:a] + block + text[b:]
    if args.check:
        if new != text:
            print(f"{DOC.relative_to(ROOT)} is out of date: run python tools/import_graph.py")
            return 1
        return 0
    DOC.write_text(new, encoding="utf-8")
    draw_svg(edges, members, SVG)
    print(
        f"wrote {DOC.relative_to(ROOT)} and {SVG.relative_to(ROOT)}: {len(edges)} edges, no cycle"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
