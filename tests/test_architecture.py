"""The layout is checked, not just described (docs/architecture.md): the import-linter
contracts of pyproject.toml, no import cycles between modules (imports inside functions
count), modules of at most 600 lines, and the wire contract's numbers only in the dialect."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import grimp

from groundstation.dialect import CMD_SET_DOMAIN

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("groundstation", "sim_backend", "missions")
GENERATED = {ROOT / "groundstation" / "dialect" / "wukong.py"}  # made by mavgen
MAX_LINES = 600


def _sources(*folders: str) -> list[Path]:
    return sorted(p for f in folders for p in (ROOT / f).rglob("*.py")
                  if ".venv" not in p.parts and p not in GENERATED)


def test_import_contracts_hold() -> None:
    lint = Path(sys.executable).parent / "lint-imports"
    run = subprocess.run([str(lint), "--no-cache"], cwd=ROOT, capture_output=True, text=True)
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-2000:]


def _cycles(graph: grimp.ImportGraph) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph.find_modules_directly_imported_by(v):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for module in sorted(graph.modules):
        if module not in index:
            visit(module)
    return out


def test_no_module_cycles() -> None:
    graph = grimp.build_graph(*PACKAGES, cache_dir=None)
    assert _cycles(graph) == []


def test_modules_are_short() -> None:
    long = {str(p.relative_to(ROOT)): n for p in _sources(*PACKAGES, "tests", "benchmarks")
            if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert long == {}


def test_the_domain_command_number_lives_in_the_dialect() -> None:
    number = re.compile(rf"(?<![\d.]){CMD_SET_DOMAIN}(?![\d.])")
    dialect = ROOT / "groundstation" / "dialect"
    found = [str(p.relative_to(ROOT)) for p in _sources(*PACKAGES, "tests", "benchmarks", "docs")
             if dialect not in p.parents and number.search(p.read_text())]
    assert found == []


def test_the_readme_layout_names_files_that_exist() -> None:
    readme = (ROOT / "README.md").read_text()
    layout = readme.split("## Layout", 1)[1].split("\n## ", 1)[0]
    named = re.findall(r"`((?:groundstation|sim_backend|missions|docs)/[\w/.]*)`", layout)
    assert len(named) > 20
    assert [p for p in named if not (ROOT / p).exists()] == []
