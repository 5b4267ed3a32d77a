"""The package's layers, read from the code's own imports (AST): the rules of docs/architecture.md.

* ``LAYERS`` is the one declaration of the order: a module imports only modules of its own
  layer or of the layers before it.
* No import cycle between modules (imports inside functions count).
* No ``_private`` name imported from another package.
* No import statement inside a function, except of the heavy third-party libraries in
  ``LAZY`` (so that ``octopid presets`` does not start plotly or Dask) and in the package's
  facade ``octopid/__init__.py`` (``octopid.simulate`` and friends, imported on first use).
* No old module path (``octopid._moved.MOVED``) imported from inside the package.
* No module longer than ``MAX_LINES``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import octopid
from octopid import _moved

PKG = Path(octopid.__file__).resolve().parent

#: the layers, bottom first; a name is a top-level module or package of ``octopid``
LAYERS: tuple[tuple[str, ...], ...] = (
    ("_numba_cache", "_moved", "validate", "flags", "memory", "jsonable", "jit"),  # foundation
    ("world",),  # wind, aero, sensors, faults, ground, rng
    ("vehicle",),  # airframe, dynamics, allocation
    ("estimation",),  # the state estimator
    ("mission",),  # trajectories and the reference layout
    ("control",),  # the control laws and their dispatch
    ("kernel",),  # the compiled loop, bundle, batch, in-flight metrics, Result
    ("scenario",),  # TOML -> validated sections -> bundle
    ("metrics",),  # the metric catalogue and a flight's metrics
    ("output",),  # files, CSV / Parquet, figures, pages
    ("analysis",),  # check, tune, reproduce
    ("study",),  # montecarlo, compare on Dask
    ("gym", "cli", "commands"),  # front ends (commands: the bodies of the cli's commands)
)

#: third-party modules that may be imported inside a function (heavy, needed by few commands)
LAZY = frozenset({"plotly", "dask", "distributed", "matplotlib", "mpl_toolkits",  # matplotlib's 3-D axes
                  "gymnasium", "pyarrow",
                  "pandas", "scipy", "control", "tomli_w", "rich", "mcap", "mcap_protobuf",
                  "foxglove_schemas_protobuf", "google", "cma"})

#: the package facade, whose ``__getattr__`` imports the public names on first use
FACADE = "octopid"

#: lines of a module at most
MAX_LINES = 650


def _modules() -> dict[str, Path]:
    out = {}
    for p in PKG.rglob("*.py"):
        rel = p.relative_to(PKG).with_suffix("").parts
        out[".".join(("octopid", *(rel[:-1] if rel[-1] == "__init__" else rel)))] = p
    return out


MODS = _modules()


def _layer(mod: str) -> int:
    top = mod.split(".")[1] if mod.count(".") else ""
    for i, names in enumerate(LAYERS):
        if top in names:
            return i
    raise AssertionError(f"{mod}: its top-level name {top!r} is in no layer of LAYERS")


def _package(mod: str) -> str:
    """``octopid.world`` for ``octopid.world.wind``; a top-level module is its own package."""
    parts = mod.split(".")
    return ".".join(parts[:2])


class _Import:
    def __init__(self, target: str, names: list[str], line: int, in_function: bool):
        self.target, self.names, self.line, self.in_function = target, names, line, in_function


def _imports(mod: str, text: str | None = None) -> list[_Import]:
    path = MODS[mod]
    tree = ast.parse(path.read_text() if text is None else text)
    pkg = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
    inner = {id(n) for f in ast.walk(tree) if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))
             for n in ast.walk(f) if isinstance(n, (ast.Import, ast.ImportFrom))}
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                parts = pkg.split(".")[: len(pkg.split(".")) - (node.level - 1)]
                base = ".".join([*parts, *([node.module] if node.module else [])])
            else:
                base = node.module or ""
            names = [a.name for a in node.names]
            subs = [f"{base}.{n}" for n in names if f"{base}.{n}" in MODS]
            for t in [base, *subs]:
                out.append(_Import(t, [] if t in subs else names, node.lineno, id(node) in inner))
        elif isinstance(node, ast.Import):
            for a in node.names:
                out.append(_Import(a.name, [], node.lineno, id(node) in inner))
    return out


IMPORTS = {m: _imports(m) for m in MODS}


def _internal(target: str) -> str | None:
    """The package module ``target`` names (``octopid.x.y`` or a parent that exists), or None."""
    if not (target == "octopid" or target.startswith("octopid.")):
        return None
    while target not in MODS and "." in target:
        target = target.rpartition(".")[0]
    return target


def _graph() -> dict[str, set[str]]:
    g: dict[str, set[str]] = {m: set() for m in MODS}
    for m, imps in IMPORTS.items():
        for imp in imps:
            t = _internal(imp.target)
            if t is not None and t != m and t != FACADE:
                g[m].add(t)
    return g


def test_every_module_is_in_a_layer():
    for m in MODS:
        if m != FACADE:
            _layer(m)


def test_each_layer_imports_only_the_layers_below_it():
    bad = []
    for m, imps in IMPORTS.items():
        if m == FACADE:
            continue
        for imp in imps:
            t = _internal(imp.target)
            if t is None or t == FACADE:
                continue
            if _layer(t) > _layer(m):
                bad.append(f"{MODS[m].relative_to(PKG)}:{imp.line} {m} -> {t}")
    assert not bad, "imports up the layers:\n" + "\n".join(sorted(set(bad)))


def test_no_import_cycle():
    g = _graph()
    state: dict[str, int] = {}
    cycles = []

    def visit(n, path):
        state[n] = 1
        for t in sorted(g[n]):
            if state.get(t) == 1:
                cycles.append(" -> ".join([*path[path.index(t):], t]))
            elif t not in state:
                visit(t, [*path, t])
        state[n] = 2

    for n in sorted(g):
        if n not in state:
            visit(n, [n])
    assert not cycles, "import cycles:\n" + "\n".join(cycles)


def test_no_private_name_imported_across_packages():
    bad = []
    for m, imps in IMPORTS.items():
        for imp in imps:
            t = _internal(imp.target)
            if t is None or _package(t) == _package(m):
                continue
            priv = [n for n in imp.names if n.startswith("_") and not n.startswith("__")]
            if t.rpartition(".")[2].startswith("_") and t not in ("octopid._numba_cache",
                                                                  "octopid._moved"):
                priv.append(t)
            if priv:
                bad.append(f"{MODS[m].relative_to(PKG)}:{imp.line} {m} imports {priv} from {t}")
    assert not bad, "private names across packages:\n" + "\n".join(sorted(bad))


def test_no_import_inside_a_function_but_the_lazy_heavy_ones():
    bad = []
    for m, imps in IMPORTS.items():
        if m == FACADE:
            continue
        for imp in imps:
            if imp.in_function and imp.target.split(".")[0] not in LAZY:
                bad.append(f"{MODS[m].relative_to(PKG)}:{imp.line} imports {imp.target} in a function")
    assert not bad, "imports inside functions:\n" + "\n".join(sorted(set(bad)))


def test_no_old_path_is_imported_inside_the_package():
    old = {f"octopid.{k}" for k in _moved.MOVED}
    bad = [f"{m}:{imp.line} -> {imp.target}" for m, imps in IMPORTS.items() for imp in imps
           if imp.target in old and imp.target not in MODS]
    assert not bad, bad


def test_no_module_is_longer_than_the_limit():
    long = {str(p.relative_to(PKG)): n for p in MODS.values()
            if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not long, long


def test_the_rules_catch_what_they_are_for():
    """The checks above fail on the shapes they forbid (a test that cannot fail proves nothing)."""
    src = ("from ..kernel.sim import run_bytes\nfrom ..world.wind import _private_probe\n"
           "def f():\n    import json\n    from ..scenario import load_scenario\n")
    probe = "octopid.vehicle._probe_architecture"
    MODS[probe] = PKG / "vehicle" / "_probe_architecture.py"  # never written: parsed from src
    try:
        IMPORTS[probe] = _imports(probe, src)
        for check in (test_each_layer_imports_only_the_layers_below_it,
                      test_no_private_name_imported_across_packages,
                      test_no_import_inside_a_function_but_the_lazy_heavy_ones):
            try:
                check()
            except AssertionError as e:
                assert "_probe_architecture" in str(e), check.__name__
            else:
                raise AssertionError(f"{check.__name__} passed a forbidden import")
    finally:
        MODS.pop(probe, None)
        IMPORTS.pop(probe, None)
