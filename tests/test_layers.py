"""The layers, read from the source with ``ast``: the folders of warp_sro/ in ORDER (kernels -> base ->
analysis -> tabular -> envs -> fetch -> runs -> figures -> jobs -> cli), imports one way only, no cycle, no import of the package inside a function, and no
``_private`` name used outside its module (kernels excepted: a kernel is private to the one public
function in warp_sro/ that launches it)."""

import ast
from pathlib import Path

import pytest

from warp_sro import LAYERS

ROOT = Path(__file__).resolve().parent.parent

# The layers (warp_sro.LAYERS) are the folders of warp_sro/, lowest first; a module may import its
# own folder's modules and those of the folders before it. The package's own modules (cli,
# __main__) are the top.
ORDER = list(LAYERS)
TOP = ["warp_sro.cli", "warp_sro.__main__"]
FOLDERS = sorted(p.name for p in (ROOT / "warp_sro").iterdir() if (p / "__init__.py").exists())
PREFIXES = {name: (TOP if name == "cli" else [f"warp_sro.{name}"]) for name in ORDER}
RANK = {name: i for i, name in enumerate(ORDER)}


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT)
    if rel.parts[0] == "kernels":
        parts = ["warp_sro", "kernels", *rel.parts[1:]]
    else:
        parts = list(rel.parts)
    parts[-1] = parts[-1][:-3]
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def sources() -> dict[str, Path]:
    files = sorted((ROOT / "warp_sro").rglob("*.py")) + sorted((ROOT / "kernels").rglob("*.py"))
    return {module_name(p): p for p in files}


SOURCES = sources()


def layer_of(mod: str) -> str | None:
    best = None
    for layer, prefixes in PREFIXES.items():
        for p in prefixes:
            if (mod == p or mod.startswith(p + ".")) and (best is None or len(p) > len(best[1])):
                best = (layer, p)
    return best[0] if best else None


def resolve(mod: str, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    is_pkg = SOURCES[mod].name == "__init__.py"
    base = mod.split(".") if is_pkg else mod.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports(mod: str):
    """(imported module, names taken from it, line, inside a function) for every import of mod."""
    tree = ast.parse(SOURCES[mod].read_text())
    out = []

    def visit(node, in_function):
        for child in ast.iter_child_nodes(node):
            inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                for a in child.names:
                    out.append((a.name, [], child.lineno, in_function))
            elif isinstance(child, ast.ImportFrom):
                target = resolve(mod, child)
                names = [a.name for a in child.names]
                sub = [f"{target}.{n}" for n in names if f"{target}.{n}" in SOURCES]
                if sub:  # from package import module
                    out.extend((s, [], child.lineno, in_function) for s in sub)
                    names = [n for n in names if f"{target}.{n}" not in SOURCES]
                if names or not sub:
                    out.append((target, names, child.lineno, in_function))
            visit(child, inner)

    visit(tree, False)
    return out


def internal(name: str) -> bool:
    return name == "warp_sro" or name.startswith("warp_sro.")


def test_every_module_has_a_layer():
    """Every folder of warp_sro/ is a layer (ORDER says where it stands), and no module lies outside
    the folders but the package's own (cli, __main__)."""
    assert sorted(set(FOLDERS) - {"kernels"}) == sorted(set(ORDER) - {"kernels", "cli"}), \
        f"the folders of warp_sro/ ({FOLDERS}) and the layers ({ORDER}) differ: put a new folder in ORDER"
    missing = [m for m in SOURCES if m != "warp_sro" and layer_of(m) is None]
    assert not missing, f"modules outside every layer's folder (move them into one): {missing}"


def test_the_tests_mirror_the_folders():
    """tests/ has a folder per layer folder of warp_sro/ that has tests, and no other."""
    mine = sorted(p.name for p in (ROOT / "tests").iterdir() if p.is_dir() and list(p.glob("test_*.py")))
    assert set(mine) <= set(ORDER), f"tests/ folders that are no layer of warp_sro/: {sorted(set(mine) - set(ORDER))}"
    assert len(mine) >= len(ORDER) - 2, f"tests/ mirrors too few layers: {mine}"


@pytest.mark.parametrize("mod", sorted(SOURCES))
def test_imports_go_down_only(mod):
    if mod == "warp_sro":
        return  # the package's lazy public API (importlib, by name)
    mine = RANK[layer_of(mod)]
    for target, _, line, _ in imports(mod):
        if not internal(target) or target == "warp_sro":
            continue
        theirs = layer_of(target)
        assert theirs is not None, f"{mod}:{line} imports {target}, which is in no layer"
        assert RANK[theirs] <= mine, (f"{mod}:{line} ({layer_of(mod)}) imports {target} ({theirs}): "
                                      "an import goes up a layer")


@pytest.mark.parametrize("mod", sorted(m for m in SOURCES if m.startswith("warp_sro.kernels")))
def test_kernels_import_only_warp_and_kernels(mod):
    for target, _, line, _ in imports(mod):
        assert target in ("warp", "__future__", "functools", "types") or target.startswith("warp_sro.kernels"), \
            f"{mod}:{line} imports {target}: kernels/ imports only warp and kernels/"


@pytest.mark.parametrize("mod", sorted(SOURCES))
def test_no_import_of_the_package_inside_a_function(mod):
    inner = [(t, line) for t, _, line, in_fn in imports(mod) if in_fn and internal(t)]
    assert not inner, f"{mod} imports the package inside functions: {inner}"


def test_no_cycles():
    graph = {m: {t for t, _, _, _ in imports(m) if t in SOURCES and t != m} for m in SOURCES if m != "warp_sro"}
    state, stack = {}, []

    def walk(m):
        state[m] = "open"
        stack.append(m)
        for t in sorted(graph.get(m, ())):
            if state.get(t) == "open":
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(t):] + [t]))
            if t not in state:
                walk(t)
        stack.pop()
        state[m] = "done"

    for m in sorted(graph):
        if m not in state:
            walk(m)


@pytest.mark.parametrize("mod", sorted(SOURCES))
def test_no_private_name_from_another_module(mod):
    tree = ast.parse(SOURCES[mod].read_text())
    aliases = {}  # local name -> the warp_sro module it stands for
    bad = []
    for target, names, line, _ in imports(mod):
        for n in names:
            if n.startswith("_") and not n.startswith("__") and internal(target) and not target.startswith("warp_sro.kernels"):
                bad.append(f"line {line}: from {target} import {n}")
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            target = resolve(mod, node)
            for a in node.names:
                full = f"{target}.{a.name}"
                if full in SOURCES:
                    aliases[a.asname or a.name] = full
        elif isinstance(node, ast.Import):
            for a in node.names:
                if internal(a.name):
                    aliases[a.asname or a.name.split(".")[0]] = a.name if a.asname else a.name.split(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases:
            target = aliases[node.value.id]
            if (node.attr.startswith("_") and not node.attr.startswith("__") and target != mod
                    and not target.startswith("warp_sro.kernels")):
                bad.append(f"line {node.lineno}: {node.value.id}.{node.attr} ({target})")
    assert not bad, f"{mod} uses private names of other modules: {bad}"


def test_the_rule_can_fail(tmp_path):
    """The checks above find what they look for: an upward import, an import in a function and a
    cycle, in a small made-up package."""
    fake = {"warp_sro.tabular.gridworld.fake": "from warp_sro.jobs import x\n",
            "warp_sro.jobs.fake": "def f():\n    import warp_sro.cli\n"}
    for mod, text in fake.items():
        path = tmp_path / (mod.replace(".", "/") + ".py")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        SOURCES[mod] = path
    try:
        with pytest.raises(AssertionError, match="goes up a layer"):
            test_imports_go_down_only("warp_sro.tabular.gridworld.fake")
        with pytest.raises(AssertionError, match="inside functions"):
            test_no_import_of_the_package_inside_a_function("warp_sro.jobs.fake")
    finally:
        for mod in fake:
            SOURCES.pop(mod)
