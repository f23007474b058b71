"""The rooms' rules, read from the sources (imports inside functions included): analysis/ knows
physics and imports nothing of lab/ or drivers/; no module of lab/ imports one that imports it back."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def modules(package: str) -> dict[str, Path]:
    out = {}
    for f in (ROOT / package).rglob("*.py"):
        name = ".".join(f.relative_to(ROOT).with_suffix("").parts)
        out[name.removesuffix(".__init__")] = f
    return out


def imports(name: str, path: Path) -> set[str]:
    """Every module ``name`` imports, anywhere in its source, as dotted names (relative ones resolved)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            out |= {target} | {f"{target}.{a.name}" for a in node.names}
    return out


def test_analysis_imports_nothing_of_lab_or_drivers():
    bad = {name: sorted(m for m in imports(name, path) if m.split(".")[0] in ("lab", "drivers"))
           for name, path in modules("analysis").items()}
    assert not {k: v for k, v in bad.items() if v}


def test_no_module_of_lab_imports_one_that_imports_it_back():
    mods = modules("lab")
    graph = {n: {m for m in imports(n, p) if m in mods and m != n} for n, p in mods.items()}
    cycles = []
    for start in graph:  # a path back to start through the graph is a cycle
        seen, todo = set(), [(start, (start,))]
        while todo:
            node, path = todo.pop()
            for nxt in graph[node]:
                if nxt == start:
                    cycles.append(path + (start,))
                elif nxt not in seen:
                    seen.add(nxt)
                    todo.append((nxt, path + (nxt,)))
    assert not cycles, cycles[:3]
