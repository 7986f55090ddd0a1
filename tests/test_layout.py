"""The layout: the package root holds the library, chapters live under experiments/, no
import cycles among the project's modules, no imports inside functions but optional ones."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: imported where they are used: optional extras
OPTIONAL = {"distributed"}


def _modules() -> dict[str, Path]:
    mods = {}
    for base, prefix in (("rfpt_jax", "rfpt_jax"), ("plants", "rfpt_jax.plants")):
        for f in (ROOT / base).rglob("*.py"):
            parts = list(f.relative_to(ROOT / base).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join([prefix, *parts])] = f
    return mods


def test_no_import_cycles():
    mods = _modules()
    graph: dict[str, set[str]] = {}
    for m, f in mods.items():
        deps = set()
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            else:
                continue
            deps |= {n for n in names if n in mods and n != m}
        # a package re-exporting its own submodules is no cycle
        graph[m] = {d for d in deps if not (d.startswith(m + ".") or m.startswith(d + "."))}
    state: dict[str, int] = {}
    cycle: list[str] = []

    def visit(v: str, path: list[str]) -> bool:
        state[v] = 1
        for w in graph[v]:
            if state.get(w) == 1:
                cycle.extend(path[path.index(w) :] + [w])
                return True
            if w not in state and visit(w, [*path, w]):
                return True
        state[v] = 2
        return False

    for v in graph:
        if v not in state and visit(v, [v]):
            break
    assert not cycle, " -> ".join(cycle)


def test_no_imports_inside_functions_but_optional_ones():
    found = []
    for m, f in _modules().items():
        for fn in ast.walk(ast.parse(f.read_text())):
            if not isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            for node in ast.walk(fn):
                if isinstance(node, ast.Import | ast.ImportFrom):
                    names = (
                        [a.name for a in node.names]
                        if isinstance(node, ast.Import)
                        else [node.module or ""]
                    )
                    if not all(n.split(".")[0] in OPTIONAL for n in names):
                        found.append(f"{m}:{node.lineno} {', '.join(names)}")
    assert not found, found


def test_the_package_root_holds_the_library_only():
    root = {p.stem for p in (ROOT / "rfpt_jax").glob("*.py")}
    assert not {n for n in root if n.startswith(("braking", "traffic_"))}
    assert {"sweep", "tune", "experiments"} <= {p.name for p in (ROOT / "rfpt_jax").iterdir()}
    chapters = ROOT / "rfpt_jax" / "experiments"
    for sub in ("ch11_traffic", "ch12_abs"):
        assert (chapters / sub / "__init__.py").is_file()
