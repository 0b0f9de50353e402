"""The import graph of ``tracker``, ``priors`` and ``observations``, and the packages' public names.

Every module is parsed (``ast``); each ``import`` and ``from ... import`` statement,
at module level or inside a function, is an edge to the module it names: ``from a.b import
c`` goes to ``a.b.c`` when that is a module, else to ``a.b``.  The packages whose
``__init__`` Python runs on the way (``a`` and ``a.b``) are not edges: a package is
initialised before its submodules, so it cannot be caught in a circle by them.
"""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("tracker", "priors", "observations")

#: Circles the graph holds today, each as the sorted modules of one strongly connected
#: component: none.
KNOWN: list[list[str]] = []


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def _edges(name: str, path: Path, known: set[str]) -> set[str]:
    tree = ast.parse(path.read_text(), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name in known)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            for a in node.names:
                target = f"{module}.{a.name}"
                if target in known:
                    out.add(target)
                elif module in known:
                    out.add(module)
    out.discard(name)
    return out


def import_graph() -> dict[str, set[str]]:
    """Module -> the modules of the three packages it imports (module docstring)."""
    mods = _modules()
    known = set(mods)
    return {name: _edges(name, path, known) for name, path in mods.items()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]
    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


def a_circle(graph: dict[str, set[str]], component: list[str]) -> list[str]:
    """One circle through the first module of ``component``: ``[a, b, ..., a]``."""
    start, inside = component[0], set(component)
    paths = {start: [start]}
    frontier = [start]
    while frontier:
        nxt = []
        for v in frontier:
            for w in sorted(graph[v] & inside):
                if w == start:
                    return paths[v] + [start]
                if w not in paths:
                    paths[w] = paths[v] + [w]
                    nxt.append(w)
        frontier = nxt
    return component


def _describe(graph, found) -> str:
    return "; ".join(" -> ".join(a_circle(graph, c)) for c in found)


def test_the_parser_sees_module_and_function_level_imports():
    g = import_graph()
    assert "tracker.body" in g["tracker.filter.particle"]                 # module level
    assert "tracker.filter.initialise" in g["tracker.pipeline"]         # inside a function
    assert "priors.manifold" in g["tracker.filter.particle"]              # across packages
    assert "observations.camera" in g["observations.detections"]  # relative
    assert "tracker.api" in g["tracker"]                         # a package's names on first use


def test_the_import_graph_has_no_circle():
    g = import_graph()
    found = cycles(g)
    assert not found, f"import circles: {_describe(g, found)}"


def test_no_circle_but_the_known_ones():
    g = import_graph()
    found = cycles(g)
    assert [c for c in found if c not in KNOWN] == [], f"new import circles: {_describe(g, found)}"
    assert found == KNOWN, "a known circle is gone: remove it from KNOWN"


def test_observations_and_priors_import_nothing_of_the_tracker_but_file_writing():
    g = import_graph()
    for name, deps in g.items():
        if name.startswith("observations"):
            assert not {d for d in deps if d.split(".")[0] != "observations"}, name
        if name.startswith("priors"):
            assert not {d for d in deps if d.startswith("tracker")}, name


#: The layers inside ``tracker`` (docs/ARCHITECTURE.md), lowest first: a module imports
#: only from its own layer or a lower one.
LAYERS = [
    ("tracker.body", "tracker.metrics", "tracker.progress", "tracker.resources", "tracker.argtypes", "tracker.paths",
     "tracker.data"),
    ("tracker.baseline", "tracker.bundle", "tracker.filter", "tracker.viz", "tracker.estimates", "tracker.loglik",
     "tracker.skeleton", "tracker.window_fit", "tracker.causal_skeleton"),
    ("tracker.pipeline", "tracker.presets"),
    ("tracker.api",),
    ("tracker.app",),
]


def _layer(name: str) -> int | None:
    for i, prefixes in enumerate(LAYERS):
        if any(name == p or name.startswith(p + ".") for p in prefixes):
            return i
    return None


def test_tracker_layers_import_downwards():
    g = import_graph()
    placed = [n for n in g if n.startswith("tracker.")]
    assert all(_layer(n) is not None for n in placed), [n for n in placed if _layer(n) is None]
    upward = [(n, d) for n in placed for d in g[n] if d.startswith("tracker.") and _layer(d) > _layer(n)]
    assert upward == [], upward


@pytest.mark.parametrize("package", PACKAGES)
def test_every_public_name_resolves(package):
    mod = __import__(package)
    assert mod.__all__, package
    for name in mod.__all__:
        assert getattr(mod, name) is not None, f"{package}.{name}"
    assert set(mod.__all__) <= set(dir(mod))
    with pytest.raises(AttributeError):
        getattr(mod, "no_such_name")


def test_importing_the_packages_loads_no_filter_or_prior():
    code = ("import sys, tracker, priors, tracker.body, priors.manifold; "
            "heavy = [m for m in ('tracker.api', 'tracker.filter.particle', 'priors.kinematic', 'priors.gfmm', "
            "'priors.kernels') if m in sys.modules]; print(heavy); sys.exit(1 if heavy else 0)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


def test_the_readme_names_import():
    code = ("from tracker import Tracker, load_sequence, presets; "
            "from observations import CameraRig, Keypoints2D; "
            "from tracker.data.io import load_corpus; "
            "assert callable(Keypoints2D.load) and callable(presets.fit_prior)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
