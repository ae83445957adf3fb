"""The layering of docs/architecture.md, checked on the source: no module imports a layer
above its own (so there is no import cycle), and the commands that need no numerics load
none."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "tt3d"

#: module (or package) prefix -> layer; a module may import its own layer and those below
LAYERS = {
    "tt3d.errors": 0, "tt3d.params": 0, "tt3d.cloud": 0, "tt3d.tof": 0, "tt3d.camera": 0,
    "tt3d.colors": 0, "tt3d.sim": 0, "tt3d.survey": 0, "tt3d.evaluate": 0, "tt3d.memory": 0,
    "tt3d.arrays": 0,
    "tt3d.engine": 1, "tt3d.maps": 1, "tt3d.freespace": 1, "tt3d.io": 1,
    "tt3d.frame": 2, "tt3d.render": 2,
    "tt3d.api": 3, "tt3d.tools": 3, "tt3d.batch": 3, "tt3d.tiles": 3,
    "tt3d.cli": 4, "tt3d.__main__": 4,
}
#: same-layer imports that are not allowed: (importer prefix, imported prefix)
FORBIDDEN = [("tt3d.engine", "tt3d.io"), ("tt3d.engine", "tt3d.maps"),
             ("tt3d.io", "tt3d.engine"), ("tt3d.io", "tt3d.maps"),
             ("tt3d.maps", "tt3d.engine"), ("tt3d.maps", "tt3d.io"),
             ("tt3d.freespace", "tt3d.engine"), ("tt3d.freespace", "tt3d.io"),
             ("tt3d.freespace", "tt3d.maps"),
             ("tt3d.batch", "tt3d.tools"), ("tt3d.batch", "tt3d.api"),
             ("tt3d.tools", "tt3d.api"), ("tt3d.engine", "tt3d.freespace")]
#: the exceptions to FORBIDDEN, each with its reason: (importer module, imported prefix)
EXCEPTED = [("tt3d.engine.warmup", "tt3d.freespace")]  # a first run's compile helper


def layer(module: str) -> int:
    best = max((p for p in LAYERS if module == p or module.startswith(p + ".")), key=len)
    return LAYERS[best]


def modules():
    for path in sorted(PKG.rglob("*.py")):
        parts = path.relative_to(PKG.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        yield name, path


def imports(path: Path, name: str):
    """Every tt3d module ``path`` imports, at module level or inside functions."""
    tree = ast.parse(path.read_text())
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names if a.name.startswith("tt3d"))
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1]
                                + ([base] if base else []))
            if base.startswith("tt3d"):
                for a in node.names:  # "from tt3d.io import mapfiles" imports tt3d.io.mapfiles
                    sub = f"{base}.{a.name}"
                    yield sub if (PKG.parent / (sub.replace(".", "/") + ".py")).exists() \
                        else base


def test_no_module_imports_a_layer_above_its_own():
    bad = []
    for name, path in modules():
        if name == "tt3d":
            continue
        for target in imports(path, name):
            if target == "tt3d":
                continue  # the package root: __version__ only
            if layer(target) > layer(name):
                bad.append(f"{name} -> {target}")
            for a, b in FORBIDDEN:
                excepted = any(name == m and target.startswith(p) for m, p in EXCEPTED)
                if name.startswith(a) and target.startswith(b) and not excepted:
                    bad.append(f"{name} -> {target} (same layer, not allowed)")
    assert not bad, "\n".join(bad)


def test_the_package_root_imports_only_on_demand():
    root = PKG / "__init__.py"
    top = [n for n in ast.parse(root.read_text()).body
           if isinstance(n, (ast.Import, ast.ImportFrom))]
    assert top == []  # everything public is imported lazily by __getattr__


@pytest.mark.parametrize("argv", [["--help"], ["formats"], ["score", "--help"],
                                  ["info", "data/camcube_container.pcd"]])
def test_commands_without_numerics_load_no_numba(argv):
    code = (f"import sys, runpy; sys.argv = ['tt3d'] + {argv!r}\n"
            "try:\n    runpy.run_module('tt3d', run_name='__main__')\n"
            "except SystemExit:\n    pass\n"
            "assert 'numba' not in sys.modules, 'numba was imported'")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=PKG.parent, timeout=120)
    assert run.returncode == 0, run.stderr
