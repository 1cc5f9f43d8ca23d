"""The one rule of the house (DESIGN.md, "Dependency direction"), enforced on the source.

Every module is read with :mod:`ast`, and three kinds of import count:

- import statements anywhere (inside functions too, so that a lazy import cannot slip past),
  relative ones (``from . import x``, ``from ..graph import y``) resolved against the module's
  package;
- lookups by name: the first argument of ``importlib.import_module``,
  ``importlib.util.find_spec``, ``importlib.resources.files`` (and the other functions of
  :data:`LOOKUPS`), ``__import__``, when it is a string literal (a relative one resolved against
  the ``package=`` literal or the module's own package);
- any other string literal that is a dotted ``twinslam.<part>...`` name: reading another part's
  package data by its name (``pkgutil.get_data("twinslam.compare", ...)``) is an arrow too.
"""

from __future__ import annotations

import ast
import re
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PARTS = ("frontend", "sim", "ekf", "graph", "compare")

#: Which of our parts each part may import.
ALLOWED: dict[str, set[str]] = {
    "frontend": {"frontend"},
    "sim": {"frontend", "sim"},
    "ekf": {"frontend", "ekf"},
    "graph": {"frontend", "graph"},
    "compare": set(PARTS),
}
#: Third-party modules that the pure parts must not import (no plotting, CLI or file formats).
FORBIDDEN_IN_CORE = {"matplotlib", "argparse", "rosbags", "rich", "evo"}
CORE = ("frontend", "ekf", "graph")

#: Functions whose first argument names a module or package (importlib, importlib.util,
#: importlib.resources and its legacy API, pkgutil).
LOOKUPS = {
    "__import__",
    "import_module",
    "find_spec",
    "find_loader",
    "files",
    "as_file",
    "contents",
    "is_resource",
    "open_binary",
    "open_text",
    "read_binary",
    "read_text",
    "get_data",
}
#: A string literal that is nothing but a dotted name under ``twinslam``.
TWINSLAM_NAME = re.compile(r"twinslam(\.[A-Za-z_][A-Za-z0-9_]*)+")


def module_name(path: Path) -> tuple[str, bool]:
    """The installed name of a source file (``frontend/sources/mrclam.py`` ->
    ``twinslam.frontend.sources.mrclam``) and whether it is a package (``__init__.py``)."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    is_package = parts[-1] == "__init__"
    if is_package:
        parts.pop()
    return ".".join(["twinslam", *parts]), is_package


def _resolve(name: str, level: int, package: str) -> str:
    """``from <level dots><name>`` inside ``package``, as an absolute name."""
    pieces = package.split(".")
    if level - 1 >= len(pieces):
        raise ValueError(f"relative import beyond the top-level package: {'.' * level}{name}")
    base = ".".join(pieces[: len(pieces) - (level - 1)])
    return f"{base}.{name}" if name else base


def _call_name(func: ast.expr) -> str | None:
    if isinstance(func, ast.Name):
        return func.id
    if isinstance(func, ast.Attribute):
        return func.attr
    return None


def _literal(node: ast.expr | None) -> str | None:
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value
    return None


def imports_in(source: str, module: str, *, is_package: bool = False) -> list[str]:
    """Every module name that ``source`` (the text of ``module``) imports or looks up, in the
    order found (see the module docstring for what counts)."""
    package = module if is_package else module.rpartition(".")[0]
    tree = ast.parse(source)
    names: list[str] = []
    looked_up: set[int] = set()  # string constants already taken as a lookup's argument
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.extend(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                base = node.module or ""
            else:
                base = _resolve(node.module or "", node.level, package)
            if node.module is None or base == "twinslam":
                # `from . import x`, `from twinslam import graph`: the names are modules
                names.extend(f"{base}.{alias.name}" for alias in node.names)
            else:
                names.append(base)
        elif isinstance(node, ast.Call) and _call_name(node.func) in LOOKUPS and node.args:
            first = node.args[0]
            name = _literal(first)
            if name is None:
                continue
            looked_up.add(id(first))
            if name.startswith("."):
                level = len(name) - len(name.lstrip("."))
                given = [k.value for k in node.keywords if k.arg == "package"] + node.args[1:2]
                anchor = _literal(given[0]) if given else None
                looked_up.update(id(g) for g in given)
                names.append(_resolve(name[level:], level, anchor or package))
            else:
                names.append(name)
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Constant)
            and isinstance(node.value, str)
            and id(node) not in looked_up
            and TWINSLAM_NAME.fullmatch(node.value)
        ):
            names.append(node.value)
    return names


def _imports(path: Path) -> list[str]:
    module, is_package = module_name(path)
    return imports_in(path.read_text(encoding="utf-8"), module, is_package=is_package)


def _modules(part: str) -> list[Path]:
    return sorted((ROOT / part).rglob("*.py"))


def arrow_violations(part: str, names: list[str]) -> list[str]:
    """The names among ``names`` (imported by a module of ``part``) that break the arrows."""
    bad = []
    for name in names:
        pieces = name.split(".")
        if pieces[0] in PARTS:
            bad.append(f"'import {name}' (use twinslam.{name})")
        if pieces[0] == "twinslam" and len(pieces) > 1 and pieces[1] not in ALLOWED[part]:
            bad.append(f"imports {name}")
    return bad


@pytest.mark.parametrize("part", PARTS)
def test_parts_import_only_what_the_arrows_allow(part: str) -> None:
    bad = [
        f"{path.relative_to(ROOT)}: {why}"
        for path in _modules(part)
        for why in arrow_violations(part, _imports(path))
    ]
    assert bad == []


@pytest.mark.parametrize("part", CORE)
def test_core_parts_import_no_plotting_cli_or_file_formats(part: str) -> None:
    bad = []
    for path in _modules(part):
        in_sources = path.is_relative_to(ROOT / "frontend" / "sources")
        for name in _imports(path):
            top = name.split(".")[0]
            if top in FORBIDDEN_IN_CORE and not (in_sources and top == "rosbags"):
                bad.append(f"{path.relative_to(ROOT)}: imports {name}")
    assert bad == []


def test_only_sources_and_export_import_rosbags() -> None:
    users = {
        str(path.relative_to(ROOT))
        for part in PARTS
        for path in _modules(part)
        if any(name.split(".")[0] == "rosbags" for name in _imports(path))
    }
    allowed = {u for u in users if u.startswith("frontend/sources/") or u == "compare/export.py"}
    assert users == allowed


# --------------------------------------------------------------------------------------------
# the detector itself, on small sources
# --------------------------------------------------------------------------------------------


def _found(source: str, module: str = "twinslam.frontend.sources.m", **kw: bool) -> list[str]:
    return imports_in(textwrap.dedent(source), module, **kw)


def test_the_checker_sees_imports_inside_functions(tmp_path: Path) -> None:
    module = tmp_path / "m.py"
    module.write_text("def f():\n    import matplotlib.pyplot\n    from twinslam.ekf import slam\n")
    found = imports_in(module.read_text(), "twinslam.frontend.m")
    assert found == ["matplotlib.pyplot", "twinslam.ekf"]


def test_the_checker_resolves_relative_imports_against_the_package() -> None:
    source = """
        from . import rosbag
        from .rosbag import read
        from .. import graph
        from ..types import Recording
        from ...compare import metrics
    """
    assert _found(source) == [
        "twinslam.frontend.sources.rosbag",
        "twinslam.frontend.sources.rosbag",
        "twinslam.frontend.graph",
        "twinslam.frontend.types",
        "twinslam.compare",
    ]


def test_a_package_init_is_its_own_package() -> None:
    source = "from . import slam\nfrom ..graph import slam as g\n"
    found = _found(source, "twinslam.ekf", is_package=True)
    assert found == ["twinslam.ekf.slam", "twinslam.graph"]


def test_the_checker_reads_the_names_imported_from_the_top_package() -> None:
    assert _found("from twinslam import graph, ekf\n") == ["twinslam.graph", "twinslam.ekf"]


def test_the_checker_refuses_a_relative_import_above_the_top_package() -> None:
    with pytest.raises(ValueError, match="beyond the top-level package"):
        _found("from ..... import x\n")


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        (
            'import importlib\nimportlib.import_module("twinslam.compare.metrics")\n',
            ["importlib", "twinslam.compare.metrics"],
        ),
        (
            'from importlib import import_module\nm = import_module("matplotlib.pyplot")\n',
            ["importlib", "matplotlib.pyplot"],
        ),
        (
            'import importlib.util\nspec = importlib.util.find_spec("twinslam.compare")\n',
            ["importlib.util", "twinslam.compare"],
        ),
        (
            'import importlib.resources\np = importlib.resources.files("twinslam.compare")\n',
            ["importlib.resources", "twinslam.compare"],
        ),
        (
            'from importlib import resources\np = resources.files("twinslam.sim") / "worlds"\n',
            ["importlib", "twinslam.sim"],
        ),
        ('m = __import__("twinslam.graph.slam")\n', ["twinslam.graph.slam"]),
        (
            'import pkgutil\nd = pkgutil.get_data("twinslam.compare", "datasets/x.yaml")\n',
            ["pkgutil", "twinslam.compare"],
        ),
    ],
)
def test_the_checker_sees_lookups_by_name(source: str, expected: list[str]) -> None:
    assert _found(source) == expected


def test_the_checker_resolves_relative_lookups() -> None:
    source = """
        import importlib
        a = importlib.import_module("..types", package="twinslam.frontend.sources")
        b = importlib.import_module(".rosbag", __package__)
        c = importlib.import_module("..sim", "twinslam.compare")
    """
    assert _found(source) == [
        "importlib",
        "twinslam.frontend.types",
        "twinslam.frontend.sources.rosbag",
        "twinslam.sim",
    ]


def test_any_string_naming_a_twinslam_module_counts() -> None:
    source = '''
        """Docstrings that mention twinslam.compare in a sentence do not count."""
        PACKAGE = "twinslam.compare"
        NOT_A_NAME = "twinslam.compare is where reports live"
    '''
    assert _found(source) == ["twinslam.compare"]


def test_a_lookup_or_a_relative_import_upwards_breaks_the_rule() -> None:
    source = """
        import importlib.util
        from importlib.resources import files
        from ...compare import metrics
        spec = importlib.util.find_spec("twinslam.compare")
        data = files("twinslam.sim") / "worlds"
        from . import rosbag
    """
    names = _found(source, "twinslam.frontend.sources.mrclam")
    assert arrow_violations("frontend", names) == [
        "imports twinslam.compare",
        "imports twinslam.compare",
        "imports twinslam.sim",
    ]
    assert arrow_violations("compare", names) == []
