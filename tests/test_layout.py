"""The package's structure: which module may import which, named data, the public API,
and the shipped scenes found by name after a real (non-editable) install."""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
import venv
from pathlib import Path

import pytest

from apf_viz.planning import PLANNERS

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "apf_viz"


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _imports(name: str) -> set[str]:
    """The package's modules that module ``name`` imports, anywhere in it: at the top, in
    a function, or under ``if TYPE_CHECKING`` (a type-only import still ties two modules)."""
    tree = ast.parse(MODULES[name].read_text())
    package = name if MODULES[name].name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name in MODULES}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: from the package, up level - 1
                parts = package.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1] + ([base] if base else []))
            for alias in node.names:
                full = f"{base}.{alias.name}"
                out.add(full if full in MODULES else base)
    return {m for m in out if m in MODULES and m != name}


def test_no_module_imports_itself_through_others():
    graph = {name: _imports(name) for name in MODULES}
    cycles = []

    def visit(node: str, path: list[str]) -> None:
        for nxt in graph[node]:
            if nxt in path:
                cycles.append(path[path.index(nxt) :] + [nxt])
            elif nxt not in done:
                visit(nxt, path + [nxt])
        done.add(node)

    done: set[str] = set()
    for name in graph:
        if name not in done:
            visit(name, [name])
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


LAYERS: dict[str, int] = {
    "apf_viz.checks": 0, "apf_viz._version": 0, "apf_viz.processes": 0,
    "apf_viz.planning": 1, "apf_viz.vehicle": 1,
    "apf_viz.worlds": 2,
    "apf_viz.flight": 3,
    "apf_viz.studies": 4, "apf_viz.output": 4,
    "apf_viz.app": 5,
    "apf_viz.cli": 6, "apf_viz": 6, "apf_viz.__main__": 7,
}  # fmt: skip
"""The package's rooms from the ground up: a room imports only rooms below it (or its
own modules). Rooms on one floor are peers that do not import each other: the
planners and the vehicle; the studies and what a flight leaves behind."""


def _room(module: str) -> str:
    """The room ``module`` stands in: its subpackage, or the top-level module itself."""
    parts = module.split(".")
    if len(parts) > 2 and ".".join(parts[:2]) in LAYERS:
        return ".".join(parts[:2])
    return module


def test_every_module_stands_in_a_room_and_imports_only_rooms_below_it():
    rooms = {name: _room(name) for name in MODULES}
    assert set(rooms.values()) == set(LAYERS), "a module outside the rooms, or a room without a module"
    wrong = []
    for name, room in rooms.items():
        for used in _imports(name):
            there = _room(used)
            if there != room and LAYERS[there] >= LAYERS[room]:
                wrong.append(f"{name} -> {used}")
    assert not wrong, "imports that do not go down the floors:\n" + "\n".join(wrong)


def test_the_rooms_that_were_tangled_are_apart():
    assert "apf_viz.flight.simulation" not in _imports("apf_viz.worlds.scene")
    assert "apf_viz.app.server" not in _imports("apf_viz.app.panels")
    assert _imports("apf_viz.app.runner").isdisjoint({"apf_viz.app.view", "apf_viz.app.panels"})


def _imported_where(tree: ast.AST) -> list[tuple[str, bool]]:
    """Every top-level package a module imports, and whether the import runs when the
    module is imported (at its top, not inside a function)."""
    inside: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            inside |= {id(n) for n in ast.walk(node) if n is not node}
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name.split(".")[0], id(node) not in inside) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level:
            out.append(((node.module or "").split(".")[0], id(node) not in inside))
    return out


def test_the_package_is_the_product_not_its_test_harness():
    # viser's own wire libraries (msgspec, websockets, zstandard) are for the test
    # harness that speaks its protocol (tests/studies/soak.py), never the package's;
    # Playwright (the `view` extra) only inside the functions of `apf-viz bench --view`.
    found = []
    for name, path in MODULES.items():
        for package, at_top in _imported_where(ast.parse(path.read_text())):
            if package in {"msgspec", "websockets", "zstandard"} or (package == "playwright" and at_top):
                found.append(f"{name}: {package}{' (at the top)' if at_top else ''}")
    assert not found, found


PLANNING = "apf_viz.planning"


def test_no_module_outside_the_planners_names_a_planner_or_tests_a_guides_type():
    """A planner is chosen by the user, the scene or the default (all data), and asked
    through its interface: outside :mod:`apf_viz.planning` no code compares a name with a
    planner's, looks one up by a literal name, or tests what class a planner's guide is."""
    names = set(PLANNERS)
    guide_classes = {"HarmonicGuide", "EscapeGuide", "Guide", "GuidedCrew", "HarmonicPlanner", "EscapePlanner",
                     "FieldPlanner"}  # fmt: skip
    found = []
    for name, path in MODULES.items():
        if name == PLANNING or name.startswith(PLANNING + "."):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            named = []
            if isinstance(node, ast.Compare):
                named = [c for c in [node.left, *node.comparators] if isinstance(c, ast.Constant)]
            elif isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name) and node.value.id == "PLANNERS":
                named = [node.slice]
            elif isinstance(node, ast.Call):
                callee = node.func.attr if isinstance(node.func, ast.Attribute) else getattr(node.func, "id", "")
                named = [*node.args, *(k.value for k in node.keywords)]  # a planner handed over by its name
                if callee == "isinstance" and len(node.args) == 2:
                    kinds = node.args[1].elts if isinstance(node.args[1], ast.Tuple) else [node.args[1]]
                    if any(getattr(k, "id", getattr(k, "attr", "")) in guide_classes for k in kinds):
                        found.append(f"{name}:{node.lineno}: {ast.unparse(node)}")
            for c in named:
                if isinstance(c, ast.Constant) and c.value in names:
                    found.append(f"{name}:{node.lineno}: {ast.unparse(node)}")
    assert not found, "planners named outside apf_viz.planning:\n" + "\n".join(found)


def test_only_the_app_imports_viser():
    for name, path in MODULES.items():
        if name.startswith("apf_viz.app"):
            continue
        tree = ast.parse(path.read_text())
        imported = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        imported |= {(n.module or "").split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
        assert "viser" not in imported, name


LAYOUTS = {"apf_viz.vehicle.quadrotor", "apf_viz.flight.trajectory"}
"""The modules that define the state's and the trajectory's columns."""
ARRAYS = {"state", "states", "s", "row", "rows", "trajectory", "traj", "final_state"}
"""Names the code gives state and trajectory arrays."""


def _numeric_column(node: ast.Subscript) -> bool:
    """``a[..., 3]``, ``a[:, 17:19]``, ``a[5]``: a literal number as the last index."""
    index = node.slice
    last = index.elts[-1] if isinstance(index, ast.Tuple) and index.elts else index
    if isinstance(last, ast.Constant) and isinstance(last.value, int):
        return True
    if isinstance(last, ast.Slice):
        bounds = (last.lower, last.upper)
        return any(isinstance(b, ast.Constant) and isinstance(b.value, int) and b.value != 0 for b in bounds)
    return False


def test_state_and_trajectory_columns_are_read_by_name_outside_their_layout():
    found = []
    for name, path in MODULES.items():
        if name in LAYOUTS:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name) and node.value.id in ARRAYS:
                if _numeric_column(node):
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno}: {ast.unparse(node)}")
    assert not found, "columns by number:\n" + "\n".join(found)


def test_a_result_hands_out_its_columns_by_name():
    from apf_viz import fly
    from apf_viz.flight.trajectory import COLUMNS, Col

    r = fly("paper_fig9", "modified", overrides={"sim": {"t_max": 2.0}})
    columns = r.columns()
    assert list(columns) == [name for name, _ in COLUMNS]
    assert (columns["F_x"] == r.trajectory[:, Col.F_x]).all()
    assert r["F"].shape == (len(r.trajectory), 2) and (r["F"][:, 0] == r["F_x"]).all()
    with pytest.raises(ValueError):
        r["x"][0] = 0.0  # read-only views
    with pytest.raises(KeyError, match="no trajectory column"):
        r["F_z"]


def _readme_example() -> str:
    text = (ROOT / "README.md").read_text()
    match = re.search(r"<!-- example -->\s*```python\n(.*?)```", text, re.S)
    assert match, "the README has no example marked <!-- example -->"
    return match.group(1)


def test_the_readme_example_runs_as_written(tmp_path):
    code = _readme_example()
    assert len(code.strip().splitlines()) <= 12
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].startswith("goal"), proc.stdout
    assert {line.split()[0] for line in lines[1:]} == set(PLANNERS)


@pytest.mark.slow
def test_a_wheel_installed_elsewhere_finds_the_shipped_scenes_by_name(tmp_path):
    """Built as a wheel, installed (not editable) into a new environment that sees this
    one's packages, and run from an empty folder: the README's commands, by name."""
    wheels = tmp_path / "wheels"
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                            "-w", str(wheels), str(ROOT)], capture_output=True, text=True)  # fmt: skip
    assert build.returncode == 0, build.stderr
    (wheel,) = wheels.glob("apf_viz-*.whl")
    env = tmp_path / "env"
    venv.EnvBuilder(system_site_packages=True, with_pip=False).create(env)
    python = env / "bin" / "python"
    site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          capture_output=True, text=True, check=True).stdout.strip()  # fmt: skip
    # The system site of a venv is the base interpreter's; this one also sees the
    # packages of the environment running the tests (numpy, viser...), but not its
    # editable apf_viz (a path in a .pth file is added, the .pth files there are not run).
    ours = [p for p in sys.path if p.endswith("site-packages")]
    (Path(site) / "outer.pth").write_text("\n".join(ours) + "\n")
    install = subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "-q",
                              str(wheel)], capture_output=True, text=True)  # fmt: skip
    assert install.returncode == 0, install.stderr
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    apf = env / "bin" / "apf-viz"  # the console script pip made

    clean = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}  # nothing points at the source tree

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([str(apf), *args], capture_output=True, text=True, cwd=elsewhere, env=clean, timeout=300)

    where = subprocess.run([str(python), "-c", "import apf_viz; print(apf_viz.__file__)"], capture_output=True,
                           text=True, cwd=elsewhere, env=clean).stdout  # fmt: skip
    assert where.startswith(site), where  # the installed copy, not the source tree
    listing = run("scenes")
    assert listing.returncode == 0, listing.stderr
    assert "paper_fig7" in listing.stdout and "khatib=local_minimum" in listing.stdout
    flown = run("run", "paper_fig9", "--planner", "modified", "--set", "sim.t_max=3", "--json")
    assert flown.returncode == 0, flown.stderr
    assert '"outcome": "timeout"' in flown.stdout
    missing = run("run", "paper_fig99")
    assert missing.returncode == 2 and "shipped" in missing.stderr


@pytest.mark.slow
def test_the_wheel_without_extras_imports_every_module_in_a_fresh_environment(tmp_path):
    """The package is the product: installed from its wheel with its own dependencies
    only (no test, view or cluster extra) into an environment of its own, every module
    of the package imports."""
    wheels = tmp_path / "wheels"
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                            "-w", str(wheels), str(ROOT)], capture_output=True, text=True)  # fmt: skip
    assert build.returncode == 0, build.stderr
    (wheel,) = wheels.glob("apf_viz-*.whl")
    env = tmp_path / "bare"
    venv.EnvBuilder(with_pip=True).create(env)
    python = env / "bin" / "python"
    install = subprocess.run([str(python), "-m", "pip", "install", "-q", str(wheel)], capture_output=True, text=True,
                             timeout=1200)  # fmt: skip
    assert install.returncode == 0, install.stderr[-2000:]
    code = (
        "import importlib, pkgutil, apf_viz\n"
        "names = [m.name for m in pkgutil.walk_packages(apf_viz.__path__, 'apf_viz.')]\n"
        "for name in names:\n"
        "    importlib.import_module(name)\n"
        "import sys\n"
        "extras = sorted({'playwright', 'dask', 'distributed', 'pytest', 'hypothesis'} & set(sys.modules))\n"
        "print(len(names), apf_viz.__file__, extras)\n"
    )
    clean = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([str(python), "-c", code], capture_output=True, text=True, cwd=tmp_path, env=clean,
                         timeout=300)  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    count, where, extras = out.stdout.split(maxsplit=2)
    assert int(count) == len(MODULES) - 1 and where.startswith(str(env)), out.stdout  # every module but the face
    assert extras.strip() == "[]", "an extra was imported"
    missing = subprocess.run([str(python), "-c", "import playwright"], capture_output=True, text=True)
    assert missing.returncode != 0, "the environment has no extras: Playwright is not there"

