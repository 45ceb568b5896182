"""The package's layers (docs/README.md): which subpackage may import which, no import
cycles, and modules of a readable size. Read from the source with ``ast``."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "jaxcollab"
MAX_LINES = 420  # "about 400": one concept a module

# Layer of each subpackage, and the layers it may import from (itself included).
ALLOWED = {
    "core": {"core"},
    "sim": {"core", "sim"},
    "studies": {"core", "sim", "studies"},
    "realtime": {"core", "realtime"},
    "tools": {"core", "sim", "studies", "tools"},
    "cli": {"core", "sim", "studies", "realtime", "tools", "cli"},
    # The NumPy transcription of the paper, the tests' oracle: it imports nothing of the
    # controller, and nothing of the package imports it (only tests and benchmarks).
    "reference": {"reference"},
}
# What the reference layer may import besides itself: no JAX, nothing it is checked on.
REFERENCE_IMPORTS = {"math", "numpy", "mujoco", "coal"}


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _layer(module: str) -> str:
    parts = module.split(".")
    if len(parts) > 1 and parts[1] in ("sim", "studies", "realtime", "tools", "cli", "reference"):
        return parts[1]
    return "core"  # jaxcollab/*.py, constraints/, models


def _all_imports(path: Path):
    """Every module ``path`` imports (at any depth of the file), with its line."""
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            base = node.module
            names = [base] + [f"{base}.{a.name}" for a in node.names]
        else:
            continue
        for name in names:
            yield name, node.lineno


def _imports(path: Path, module: str):
    """Every jaxcollab module ``path`` imports (at any depth of the file)."""
    for name, line in _all_imports(path):
        if name.split(".")[0] == "jaxcollab":
            yield name, line


MODULES = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _resolve(name):
    """The module an imported name lives in (``jaxcollab.sim.Trajectory`` -> sim)."""
    while name not in MODULES and "." in name:
        name = name.rsplit(".", 1)[0]
    return name


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_respect_the_layers(module):
    here = _layer(module)
    for name, line in _imports(MODULES[module], module):
        there = _layer(_resolve(name))
        assert there in ALLOWED[here], (
            f"{module}:{line} imports {name} ({there} layer); the {here} layer may import "
            f"only from {sorted(ALLOWED[here])}"
        )


@pytest.mark.parametrize("module", sorted(m for m in MODULES if _layer(m) == "reference"))
def test_the_reference_imports_no_jax(module):
    """The oracle computes nothing with what it checks: numpy, mujoco, coal only."""
    for name, line in _all_imports(MODULES[module]):
        top = name.split(".")[0]
        assert top in REFERENCE_IMPORTS or top == "jaxcollab", f"{module}:{line} imports {name}"


def test_no_import_cycles_at_module_level():
    graph = {}
    for module, path in MODULES.items():
        tree = ast.parse(path.read_text())
        deps = set()
        for node in tree.body:  # module level only: imports inside functions are lazy
            if isinstance(node, ast.ImportFrom) and node.module:
                for a in node.names:
                    dep = _resolve(f"{node.module}.{a.name}")
                    if dep.startswith("jaxcollab") and dep != module:
                        deps.add(dep)
            elif isinstance(node, ast.Import):
                deps |= {_resolve(a.name) for a in node.names if a.name.startswith("jaxcollab")}
        # A package's __init__ importing its own submodules is how packages work.
        graph[module] = {d for d in deps if not d.startswith(module + ".")}
    state = {}

    def visit(m, path):
        state[m] = "open"
        for d in sorted(graph.get(m, ())):
            assert state.get(d) != "open", f"import cycle: {' -> '.join(path + [m, d])}"
            if d not in state:
                visit(d, path + [m])
        state[m] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m, [])


@pytest.mark.parametrize("module", sorted(MODULES))
def test_modules_stay_readable(module):
    n = len(MODULES[module].read_text().splitlines())
    assert n <= MAX_LINES, f"{module} has {n} lines; split it by concept (<= {MAX_LINES})"


def test_the_layering_test_can_fail(tmp_path):
    """A core module importing the simulation layer is caught."""
    bad = tmp_path / "bad.py"
    bad.write_text("from jaxcollab.sim import rollout\n")
    layers = {_layer(_resolve(name)) for name, _ in _imports(bad, "jaxcollab.bad")}
    assert layers == {"sim"} and not layers <= ALLOWED["core"]
    # ... and so is the oracle importing the controller, or the controller the oracle.
    bad.write_text("from jaxcollab import dls\n")
    layers = {_layer(_resolve(name)) for name, _ in _imports(bad, "jaxcollab.reference.bad")}
    assert layers == {"core"} and not layers <= ALLOWED["reference"]
    bad.write_text("from jaxcollab.reference import dls\n")
    layers = {_layer(_resolve(name)) for name, _ in _imports(bad, "jaxcollab.bad")}
    assert layers == {"reference"} and not layers <= ALLOWED["core"]
