"""The import graph of jaxarm, jaxneat and experiments, read from the source with `ast` (nothing is imported):
no cycle, function-level imports counted, and a function-level import only for an optional dependency that is
imported on use on purpose (so a missing one fails only the feature that needs it). And what importing the
libraries loads, in a fresh interpreter."""

import ast
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = ("jaxarm", "jaxneat", "experiments")
# Optional dependencies (pyproject extras / benchmark comparisons): imported inside the function that needs them.
LAZY_ALLOWED = {"neat", "evosax", "gymnax", "mujoco"}


def module_files() -> dict[str, pathlib.Path]:
    files = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            files[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return files


def imports(name: str, path: pathlib.Path, known) -> list[tuple[str, bool, int]]:
    """(imported module, at function level?, line) of every import in a module: `from a import b` names a.b if
    that is a module, else a; relative imports resolved."""
    tree = ast.parse(path.read_text(), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []

    def visit(node, nested):
        for child in ast.iter_child_nodes(node):
            inner = nested or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef))
            if isinstance(child, ast.Import):
                found.extend((alias.name, nested, child.lineno) for alias in child.names)
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    anchor = package.split(".")[:len(package.split(".")) - (child.level - 1)]
                    base = ".".join(anchor + ([base] if base else []))
                for alias in child.names:
                    target = f"{base}.{alias.name}"
                    found.append((target if target in known else base, nested, child.lineno))
            visit(child, inner)

    visit(tree, False)
    return found


def graph():
    files = module_files()
    edges, lazy = {}, []
    for name, path in files.items():
        edges[name] = set()
        for target, nested, line in imports(name, path, files):
            if nested:
                lazy.append((f"{path.relative_to(ROOT)}:{line}", target))
            if target in files and target != name:
                edges[name].add(target)
    return edges, lazy


def find_cycle(edges) -> list[str] | None:
    """One cycle of the directed graph (a list of modules, first = last), or None."""
    state, stack = {}, []

    def walk(node):
        state[node] = "open"
        stack.append(node)
        for target in sorted(edges[node]):
            if state.get(target) == "open":
                return stack[stack.index(target):] + [target]
            if target not in state and (cycle := walk(target)):
                return cycle
        state[node] = "done"
        stack.pop()
        return None

    for node in sorted(edges):
        if node not in state and (cycle := walk(node)):
            return cycle
    return None


def test_the_graph_finder_sees_cycles_and_nested_imports(tmp_path):
    # the checks on the project can only pass if they would see a cycle and a function-level import
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None
    source = tmp_path / "m.py"
    source.write_text("import os\nfrom . import x\ndef f():\n    from jaxneat import neat\n")
    found = imports("pkg.m", source, {"pkg.x", "jaxneat.neat"})
    assert found == [("os", False, 1), ("pkg.x", False, 2), ("jaxneat.neat", True, 4)]


def test_no_import_cycle():
    edges, _ = graph()
    assert len(edges) > 60  # every module was read
    assert find_cycle(edges) is None, " -> ".join(find_cycle(edges))


def test_function_level_imports_are_only_of_optional_dependencies():
    _, lazy = graph()
    wrong = [f"{where}: {target}" for where, target in lazy if target.split(".")[0] not in LAZY_ALLOWED]
    assert not wrong, "function-level imports:\n" + "\n".join(wrong)


def test_importing_the_libraries_does_not_load_matplotlib():
    """matplotlib takes about a second to import: only the drawing modules (`jaxneat.draw`, `jaxarm.plot`)
    load it, not `import jaxneat` or `import jaxarm` (a fresh interpreter, so nothing is imported before)."""
    code = "import sys, jaxarm, jaxneat; print(sorted(m for m in sys.modules if m.split('.')[0] == 'matplotlib'))"
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() == "[]"
