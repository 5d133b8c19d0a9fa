"""The package's layout: every import runs one way (no cycles, imports inside functions included), no module reaches
into another's private names, no file in camp_warp/ is longer than a reader can hold, and a normal (non-editable)
install holds and imports every module."""

import ast
import os
import subprocess
import sys
from pathlib import Path


ROOT = Path(__file__).resolve().parents[1]
# Source folder -> import name, as pyproject.toml maps them.
FOLDERS = {"camp_warp": "camp_warp", "kernels": "camp_warp.kernels", "robots": "camp_warp.robots",
           "scenes": "camp_warp.scenes"}
MAX_LINES = 600


def modules() -> dict[str, Path]:
    out = {}
    for folder, name in FOLDERS.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = list(path.relative_to(ROOT / folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join([name] + parts)] = path
    return out


def _imports(name: str, path: Path, known: set[str]):
    """(imported module, line, the names taken from it) for every import of a camp_warp module in the file."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("camp_warp"):
                    yield alias.name, node.lineno, [], alias.asname or alias.name
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(up + ([base] if base else []))
            if not base.startswith("camp_warp"):
                continue
            plain = []
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                if sub in known:   # `from camp_warp import workers`: the module itself
                    yield sub, node.lineno, [], alias.asname or alias.name
                else:
                    plain.append(alias.name)
            if plain:
                yield base, node.lineno, plain, None


def graph():
    mods = modules()
    known = set(mods)
    edges: dict[str, set[str]] = {m: set() for m in mods}
    private = []
    for name, path in mods.items():
        aliases = {}
        for target, line, names, alias in _imports(name, path, known):
            if target not in known:
                continue
            if target != name:
                edges[name].add(target)
            if alias:
                aliases[alias.split(".")[0] if "." in alias and alias == target else alias] = target
            for n in names:
                if n.startswith("_") and not n.startswith("__") and target != name:
                    private.append(f"{path.relative_to(ROOT)}:{line} imports {target}.{n}")
        for node in ast.walk(ast.parse(path.read_text())):   # module._name through an imported module
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases:
                if node.attr.startswith("_") and not node.attr.startswith("__") and aliases[node.value.id] != name:
                    private.append(f"{path.relative_to(ROOT)}:{node.lineno} reads {aliases[node.value.id]}.{node.attr}")
    return mods, edges, private


def _cycle(edges) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for t in sorted(edges[m]):
            if state.get(t) == 1:
                return stack[stack.index(t):] + [t]
            if t not in state and (found := visit(t)):
                return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(edges):
        if m not in state and (found := visit(m)):
            return found
    return None


def test_imports_run_one_way():
    _, edges, _ = graph()
    # The package's __init__ re-exports the public names: it sits above every module but the command line's.
    importers = [m for m, ts in edges.items() if "camp_warp" in ts and m not in ("camp_warp.cli", "camp_warp.__main__")]
    assert not importers, f"modules that import the package camp_warp itself: {importers}"
    assert _cycle(edges) is None, " -> ".join(_cycle(edges))


def test_no_module_uses_another_modules_private_names():
    _, _, private = graph()
    assert not private, "\n".join(private)


def test_files_stay_short():
    long = {str(p.relative_to(ROOT)): n for p in (ROOT / "camp_warp").rglob("*.py")
            if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not long, f"over {MAX_LINES} lines: {long}"


def test_the_cycle_finder_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_a_normal_install_holds_and_imports_every_module(tmp_path):
    """pip install . (not editable) into a folder: every module imports from there, so every subpackage is listed
    in pyproject.toml and nothing needs the source tree."""
    target = tmp_path / "site"
    build = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--quiet",
                            "--target", str(target), str(ROOT)], capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stderr[-3000:]
    names = sorted(modules())
    code = ("import importlib, sys\n"
            f"for name in {names!r}:\n"
            "    m = importlib.import_module(name)\n"
            f"    assert m.__file__.startswith({str(target)!r}), (name, m.__file__)\n"
            "print(len(sys.modules))\n")
    env = {**os.environ, "PYTHONPATH": str(target)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, env=env,
                         cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
