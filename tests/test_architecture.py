"""The layout: imports run one way (benchmarks -> controllers -> mr_suspension_env) without circles,
function-level imports included, and each package's subpackages are named for their jobs."""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LAYERS = {"mr_suspension_env": 0, "controllers": 1, "benchmarks": 2}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, Path]:
    return {module_name(path): path for package in LAYERS for path in sorted((ROOT / package).rglob("*.py"))}


def imported(name: str, path: Path) -> Iterator[str]:
    """The project modules (and names inside them) that module ``name`` imports, anywhere in it."""
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = ".".join(package[:len(package) - node.level + 1]) if node.level else ""
            module = ".".join(part for part in (base, node.module or "") if part)
            targets = [module, *(f"{module}.{alias.name}" for alias in node.names)]
        else:
            continue
        yield from (target for target in targets if target.split(".")[0] in LAYERS)


def graph() -> dict[str, set[str]]:
    found = modules()
    edges: dict[str, set[str]] = {name: set() for name in found}
    for name, path in found.items():
        for target in imported(name, path):
            if target in found and target != name and not name.startswith(target + ".") \
                    and not target.startswith(name + "."):
                edges[name].add(target)
    return edges


def circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for other in sorted(edges[node]):
            if other not in index:
                visit(other)
                low[node] = min(low[node], low[other])
            elif other in on_stack:
                low[node] = min(low[node], index[other])
        if low[node] == index[node]:
            component = []
            while True:
                top = stack.pop()
                on_stack.discard(top)
                component.append(top)
                if top == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(edges):
        if node not in index:
            visit(node)
    return found


def test_no_import_goes_up_a_layer() -> None:
    upward = [f"{name} -> {target}" for name, path in modules().items() for target in imported(name, path)
              if LAYERS[target.split(".")[0]] > LAYERS[name.split(".")[0]]]
    assert upward == []


def test_there_are_no_import_circles() -> None:
    assert circles(graph()) == []


def test_the_circle_finder_finds_a_circle() -> None:
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert circles({"a": {"b"}, "b": set()}) == []


def test_benchmarks_are_rooms_by_job() -> None:
    rooms = {path.name for path in (ROOT / "benchmarks").iterdir() if (path / "__init__.py").is_file()}
    assert rooms == {"compare", "execution", "limit", "paper", "speed", "train", "tuning"}
    loose = sorted(path.name for path in (ROOT / "benchmarks").glob("*.py"))
    assert loose == ["__init__.py", "cli.py", "reporting.py", "scores.py"]  # the helpers every room shares
