"""The import rules of gprl's layout, checked on the source (ast), so a violation fails CI.

* ``gprl.expressions`` is the bottom layer: it imports no other gprl package.
* ``gprl.gp`` is symbolic GP on DEAP trees: no torch, gymnasium, pandas, ``gprl.envs``,
  ``gprl.data``, ``gprl.models``, ``gprl.search``, ``gprl.policy`` or file formats.
* Only ``gprl.envs`` compares benchmark ids: elsewhere no comparison (``==``, ``in``) involves
  a benchmark id or alias (tables keyed by id and a benchmark chosen by name are fine).
* Module-level imports between gprl modules form no cycle.
* ``import gprl`` loads neither pandas nor gymnasium (the public API is lazy).
* The example plugins (``gprl_plugins``) import only gprl's public packages.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "gprl"
BENCHMARK_NAMES = ("gprl/MountainCar-v0", "gprl/CartPole-v0", "gprl/IndustrialBenchmark-v0",
                   "mountain-car", "cart-pole", "industrial-benchmark")


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(path): path for path in sorted(PACKAGE.rglob("*.py"))}


def imports(path: Path, *, module_level_only: bool) -> set[str]:
    """Absolute names a module imports (``from a import b`` counts as ``a`` and ``a.b``)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    nodes = tree.body if module_level_only else list(ast.walk(tree))
    if module_level_only:  # include imports under a module-level ``if`` (not TYPE_CHECKING)
        nodes = [n for n in nodes if not (isinstance(n, ast.If) and "TYPE_CHECKING" in ast.dump(n.test))]
        nodes = [inner for node in nodes for inner in (ast.walk(node) if isinstance(node, (ast.If, ast.Try)) else [node])]
    found: set[str] = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{alias.name}" for alias in node.names)
    return found


def top_level(name: str) -> str:
    return name.split(".")[0]


@pytest.mark.parametrize("name", [m for m in MODULES if m.startswith("gprl.expressions")])
def test_expressions_import_no_other_gprl_package(name):
    gprl_imports = {i for i in imports(MODULES[name], module_level_only=False) if i.startswith("gprl.")}
    assert all(i.startswith("gprl.expressions") for i in gprl_imports), sorted(gprl_imports)


GP_FORBIDDEN = ("torch", "gymnasium", "pandas", "json", "gprl.envs", "gprl.data", "gprl.models",
                "gprl.search", "gprl.policy", "gprl.front", "gprl.front_format", "gprl.cli")


@pytest.mark.parametrize("name", [m for m in MODULES if m.startswith("gprl.gp")])
def test_gp_knows_nothing_of_torch_envs_data_or_file_formats(name):
    found = imports(MODULES[name], module_level_only=True)
    bad = sorted(i for i in found if any(i == f or i.startswith(f + ".") for f in GP_FORBIDDEN))
    assert not bad, f"{name} imports {bad} at module level"


def benchmark_constants(tree: ast.AST, module: ast.Module) -> set[str]:
    """Benchmark names in ``tree``, looking through module-level constants (``CART_POLE = ...``)."""
    aliases = {
        target.id: node.value.value
        for node in module.body if isinstance(node, ast.Assign) and isinstance(node.value, ast.Constant)
        for target in node.targets if isinstance(target, ast.Name)
    }
    found = set()
    for node in ast.walk(tree):
        value = node.value if isinstance(node, ast.Constant) else aliases.get(node.id) if isinstance(node, ast.Name) else None
        if isinstance(value, str) and value in BENCHMARK_NAMES:
            found.add(value)
    return found


def test_only_the_envs_package_compares_benchmark_ids():
    offenders = []
    for name, path in MODULES.items():
        if name.startswith("gprl.envs"):
            continue
        module = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(module):
            if isinstance(node, ast.Compare) and benchmark_constants(node, module):
                offenders.append(f"{name}:{node.lineno} compares {sorted(benchmark_constants(node, module))}")
    assert not offenders, offenders


def test_module_level_imports_have_no_cycle():
    graph = {
        name: {target for target in imports(path, module_level_only=True) if target in MODULES and target != name}
        for name, path in MODULES.items()
    }
    # A package's __init__ re-exporting its submodules is not a cycle with them.
    for name in graph:
        graph[name] = {t for t in graph[name] if not (name.startswith(t + ".") and t in MODULES)}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for target in sorted(graph[node]):
            if state.get(target) == 1:
                cycle = stack[stack.index(target):] + [target]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if target not in state:
                visit(target)
        stack.pop()
        state[node] = 2

    for name in sorted(graph):
        if name not in state:
            visit(name)


def test_import_gprl_loads_neither_pandas_nor_gymnasium():
    code = "import sys, gprl; print(sorted(m for m in ('pandas', 'gymnasium', 'torch') if m in sys.modules))"
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert loaded.stdout.strip() == "[]"


def test_the_command_line_restates_the_settings_scales():
    from gprl.cli.main import SCALES as cli_scales
    from gprl.settings import SCALES

    assert cli_scales == SCALES


PUBLIC_PACKAGES = ("gprl", "gprl.models", "gprl.gp", "gprl.envs")


def private_gprl_imports(source: str) -> list[str]:
    """Modules of gprl that ``source`` imports from, other than the public packages."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            modules = [node.module]
        elif isinstance(node, ast.Import):
            modules = [alias.name for alias in node.names]
        else:
            continue
        found += [m for m in modules if top_level(m) == "gprl" and m not in PUBLIC_PACKAGES]
    return sorted(found)


def test_a_private_import_is_found():
    assert private_gprl_imports("from gprl.models.base import StepResult\nimport gprl.gp.roles") == [
        "gprl.gp.roles", "gprl.models.base"]
    assert private_gprl_imports("from gprl.models import StepResult\nimport gprl") == []


@pytest.mark.parametrize("path", sorted((ROOT / "gprl_plugins").glob("*.py")), ids=lambda path: path.name)
def test_example_plugins_import_only_the_public_api(path):
    private = private_gprl_imports(path.read_text(encoding="utf-8"))
    assert not private, f"{path.name} imports {private}; export what a plugin needs from a package's __init__"
