"""The planner's rooms: few files at the top, every room's public API resolves, each
room imports alone in a fresh process (no cycle through the rooms' ``__init__``)."""

from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ROOMS = ("game", "search", "values", "inference", "loop", "joint", "viz")


def test_the_planner_is_rooms_with_few_files_at_the_top():
    top = [p.name for p in (ROOT / "planner").iterdir() if p.suffix == ".py"]
    assert len(top) <= 8, top
    rooms = sorted(p.name for p in (ROOT / "planner").iterdir()
                   if p.is_dir() and (p / "__init__.py").exists())
    assert rooms == sorted(ROOMS)


@pytest.mark.parametrize("room", [f"planner.{r}" for r in ROOMS] + [
    f"phmcts.{r}" for r in ("wiring", "env", "experiments", "law", "commands")])
def test_every_room_names_a_public_api_that_resolves(room):
    mod = importlib.import_module(room)
    assert mod.__doc__ and len(mod.__all__) >= 2
    for name in mod.__all__:
        assert getattr(mod, name) is not None
    with pytest.raises(AttributeError):
        getattr(mod, "no_such_name")


def test_each_room_imports_alone_in_a_fresh_process():
    def resolve(room: str) -> str:
        return (f"m = importlib.import_module('planner.{room}'); "
                "[getattr(m, n) for n in m.__all__]")
    for first in ROOMS:  # each room's API resolved first, so no import order hides a cycle
        order = (first, *[r for r in ROOMS if r != first])
        code = "; ".join(["import importlib"] + [resolve(r) for r in order])
        out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                             text=True)
        assert out.returncode == 0, out.stderr[-1500:]


def test_the_composition_root_is_rooms_on_floors():
    """``phmcts/`` is rooms by role, none of its code at the top; a module of a room
    imports only its own room and the rooms on the floors below (:data:`phmcts.ROOMS`,
    lowest first), so no room can reach up into the commands."""
    import phmcts
    top = [p.name for p in (ROOT / "phmcts").iterdir() if p.suffix == ".py"]
    assert top == ["__init__.py"], top
    rooms = sorted(p.name for p in (ROOT / "phmcts").iterdir()
                   if p.is_dir() and (p / "__init__.py").exists())
    assert rooms == sorted(phmcts.ROOMS)
    floor = {r: i for i, r in enumerate(phmcts.ROOMS)}
    up = []
    for room in phmcts.ROOMS:
        for path in (ROOT / "phmcts" / room).rglob("*.py"):
            for mod in _imports(path, "phmcts"):
                other = mod.split(".")[1] if mod.count(".") else None
                if other in floor and floor[other] > floor[room]:
                    up.append(f"{path.relative_to(ROOT)} -> {mod}")
    assert not up, up


def test_each_composition_room_imports_alone_in_a_fresh_process():
    import phmcts
    for room in phmcts.ROOMS:
        code = (f"import importlib; m = importlib.import_module('phmcts.{room}'); "
                "[getattr(m, n) for n in m.__all__]")
        out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                             text=True)
        assert out.returncode == 0, (room, out.stderr[-1500:])


def _imports(path: Path, package: str) -> set[str]:
    """The first-party modules a file imports, at the top or inside a function."""
    import ast
    me = ".".join(path.relative_to(ROOT).with_suffix("").parts)
    base = me if path.name == "__init__.py" else me.rsplit(".", 1)[0]
    base = base.removesuffix(".__init__")
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                parts = base.split(".")
                mod = ".".join(parts[:len(parts) - node.level + 1] + ([node.module]
                                                                   if node.module else []))
            else:
                mod = node.module or ""
            names = [f"{mod}.{a.name}" for a in node.names] + [mod]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        out.update(n for n in names if n.split(".")[0] == package)
    return out


@pytest.mark.parametrize("package", ["planner", "phmcts"])
def test_no_import_cycle_between_modules(package):
    """Module by module (function-local imports count too; a package's ``__init__``
    re-exports do not), the imports form no cycle."""
    files = {".".join(p.relative_to(ROOT).with_suffix("").parts): p
             for p in (ROOT / package).rglob("*.py") if p.name != "__init__.py"}
    graph = {m: {n for n in _imports(p, package) if n in files and n != m}
             for m, p in files.items()}
    state: dict[str, int] = {}

    def visit(m: str, trail: list[str]) -> None:
        state[m] = 1
        for n in sorted(graph[m]):
            assert state.get(n) != 1, " -> ".join(trail + [m, n])
            if n not in state:
                visit(n, trail + [m])
        state[m] = 2
    for m in sorted(graph):
        if m not in state:
            visit(m, [])


def test_the_planner_raises_no_bad_input_errors():
    """``DataError`` (exit 2) is for outside input, which enters through ``data`` and
    the composition root; the planner checks its contracts with ``ValueError`` /
    ``TypeError``, so a broken one deep in a run is reported as the bug it is."""
    import ast
    for path in (ROOT / "planner").rglob("*.py"):
        names = {n.id for n in ast.walk(ast.parse(path.read_text())) if isinstance(n, ast.Name)}
        names |= {a.name for n in ast.walk(ast.parse(path.read_text()))
                  if isinstance(n, ast.ImportFrom) for a in n.names}
        assert "DataError" not in names, path.relative_to(ROOT)


def test_a_config_built_from_flags_turns_its_value_error_into_bad_input():
    from data.errors import DataError
    from phmcts.wiring.vocabulary import from_flags
    from planner.inference.inference import InferenceConfig
    with pytest.raises(ValueError) as raw:
        InferenceConfig(window=0)
    assert not isinstance(raw.value, DataError)
    with pytest.raises(DataError, match="window"):
        from_flags(InferenceConfig, window=0)


def _functions():
    """``(path, node, compiled)`` for every function of the packages (not the tests)."""
    import ast
    for package in ("data", "models", "training", "planner", "phmcts"):
        for path in (ROOT / package).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    compiled = any("jit" in ast.unparse(d) for d in node.decorator_list)
                    yield path.relative_to(ROOT), node, compiled


def test_no_function_is_longer_than_50_lines():
    long = [f"{p}:{n.lineno} {n.name} ({n.end_lineno - n.lineno + 1} lines)"
            for p, n, _ in _functions() if n.end_lineno - n.lineno + 1 > 50]
    assert not long, long


def test_parameters_past_8_are_keyword_only():
    """Compiled kernels too: numba takes no keyword-only parameter, so a kernel that
    would take more than 8 takes tuples (see the design's conventions)."""
    many = []
    for p, n, _ in _functions():
        pos = [a for a in n.args.posonlyargs + n.args.args if a.arg not in ("self", "cls")]
        if len(pos) > 8:
            many.append(f"{p}:{n.lineno} {n.name} ({len(pos)} positional)")
    assert not many, many
