"""docs/ARCHITECTURE.md's import flow holds in the code: a module imports only modules to its left.

Every `import` in interfuser_lite/ is read with ast (lazy ones inside functions included). viz
stands beside the chain: anyone may import it, but only inside a function (nothing needs
matplotlib until it draws); atomic and options may be imported by anyone; checks/, course/ import
anything.
"""
from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "interfuser_lite"
# docs/ARCHITECTURE.md, left to right; a name is a top-level module or package of interfuser_lite.
# driving/'s modules stand in the flow one by one: the trainer's validation metrics read
# driving/decode.py, and nothing else of the room.
FLOW = ("world", "sensors", "bev", "preprocess", "labels", "data", "model", "driving.decode", "training",
        "driving.tracker", "driving.safe_distance", "driving.safety_lp", "driving.safety_controller",
        "driving.config", "driving.agent", "driving.time_budget", "lockstep", "evaluate", "driver_diagnosis",
        "reproduce")
ROOMS_IN_FLOW = ("driving",)   # packages whose modules are placed in FLOW one by one
PART_OF = {"viz_lessons": "viz", "viz_frames": "viz"}   # the lessons' figures, a data set frame's sheet
FREE = ("viz", "checks", "course", "__main__", "__init__", "atomic", "options")   # outside the chain


def _component(parts: tuple[str, ...] | list[str]) -> str:
    """The flow's name for interfuser_lite.<parts>: a top-level module or package, or driving.<module>."""
    if parts[0] in ROOMS_IN_FLOW:
        inner = len(parts) > 1 and parts[1] != "__init__"
        return ".".join(parts[:2]) if inner else "__init__"   # the room's __init__ imports nothing
    return PART_OF.get(parts[0], parts[0])


def _imported_modules(path: Path):
    """(dotted name, at module level?) for every interfuser_lite import in `path`, lazy ones included;
    `from package import name` also names `package.name` (a submodule, when it is one)."""
    rel = path.relative_to(PKG).with_suffix("")
    tree = ast.parse(path.read_text())
    top = {id(n) for n in tree.body}
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = ["interfuser_lite", *rel.parts[:-1]][: len(rel.parts) + 1 - node.level]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            names = [module] + [f"{module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        for name in names:
            if name.split(".")[0] == "interfuser_lite":
                yield name, id(node) in top


def _imports(path: Path):
    """(component imported, at module level?) for every interfuser_lite import in `path`."""
    for name, at_top in _imported_modules(path):
        parts = name.split(".")
        if len(parts) > 1 and parts[1] != "fast_mode":
            yield _component(parts[1:]), at_top


def test_every_import_follows_the_documented_flow():
    wrong = []
    for path in sorted(PKG.rglob("*.py")):
        me = _component(path.relative_to(PKG).with_suffix("").parts)
        for other, at_top in _imports(path):
            if other == me or other in ("atomic", "options", "__init__", "__main__"):   # __main__: run as a script
                continue
            if other == "viz":
                if at_top and me not in FREE:
                    wrong.append(f"{path.relative_to(PKG)}: imports viz at module level (import it where it draws)")
                continue
            if me in FREE:
                continue
            assert me in FLOW, f"{me} is not in docs/ARCHITECTURE.md's flow (add it there and to FLOW)"
            assert other in FLOW + FREE, f"{path.relative_to(PKG)} imports {other}, which is not in the flow"
            if other in FREE or FLOW.index(other) > FLOW.index(me):
                wrong.append(f"{path.relative_to(PKG)}: {me} -> {other} goes against the flow")
    assert not wrong, "\n".join(sorted(set(wrong)))


def test_the_rooms_init_imports_nothing():
    """driving/__init__ stands outside the flow (as a name for its modules), so it must import none."""
    for room in ROOMS_IN_FLOW:
        assert not list(_imported_modules(PKG / room / "__init__.py")), f"{room}/__init__.py imports modules"


def test_viz_needs_only_the_world_at_import():
    tops = {other for other, at_top in _imports(PKG / "viz.py") if at_top}
    assert tops <= {"world", "atomic"}, tops


def _module_name(path: Path) -> str:
    parts = path.relative_to(PKG.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def test_no_import_circle_between_modules():
    """No module reaches itself through imports (lazy ones included): each edge is a dependency, so a
    circle means two modules that cannot be read, or changed, one without the other."""
    files = {_module_name(p): p for p in PKG.rglob("*.py")}
    graph = {name: sorted({m for m, _ in _imported_modules(path) if m in files and m != name})
             for name, path in files.items()}
    done, on_path, circles = set(), [], []

    def visit(name: str) -> None:
        if name in on_path:
            circles.append(" -> ".join(on_path[on_path.index(name):] + [name]))
            return
        if name in done:
            return
        on_path.append(name)
        for other in graph[name]:
            visit(other)
        on_path.pop()
        done.add(name)

    for name in sorted(graph):
        visit(name)
    assert not circles, "import circles:\n" + "\n".join(circles)
