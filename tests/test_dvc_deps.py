"""Every ``dvc.yaml`` stage depends on all the code its command imports (issue 14 item 6), so no code
change can leave a cached output that a rerun would trust.

The code a command runs is found statically, from its module in the CLI's command table:

* every ``import`` / ``from ... import`` of ``psvdata`` / ``psvnet`` at any level of a module (a
  function-level import runs when the command calls that function), with the packages above each
  module (their ``__init__`` runs on import);
* in modules that load by name (they import :mod:`importlib`: the method, reader and converter
  registries), every string constant naming a ``psvdata`` / ``psvnet`` module (``"pkg.mod:attr"``);
* except the body of a package's PEP 562 ``__getattr__`` (``psvnet.Predictor``, the re-exports of
  ``psvdata.convert``): importing a submodule does not run it.

Every matrix / foreach item is checked with its own command and deps, as DVC expands them. The method
registry's strings count only for the methods the item runs (``--method M``, ``--methods A,B``, a
checkpoint ``runs/.../M/labels_L``): a stage of one method depends on its own module and networks, not on
the other methods' (so a change to PSV-Net does not rerun the baselines); likewise the converter and reader
registries' strings count only for the dataset a ``psvdata convert D`` item converts. An item that names no method
loads any method by name and must depend on them all. A dependency on a folder covers every file under it.
"""

from __future__ import annotations

import ast
import re
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("psvdata", "psvnet")
MODULE_STRING = re.compile(r"^(psvdata|psvnet)(\.\w+)+(:\w+)?$")
METHOD_NAMES = (re.compile(r"--method (\w+)"), re.compile(r"--methods ([\w,]+)"),
                re.compile(r"--checkpoint runs/\S*?/(\w+)/labels_\d+"))
DATASET_NAMES = (re.compile(r"^psvdata convert (\w+)"),)
# a module that loads by name -> (the file and name of the table of entries it loads, the patterns of an
# expanded command that name the entries it runs); the convert package's lazy re-exports name the converters
CONVERTERS = (ROOT / "psvdata" / "convert" / "registry.py", "CONVERTERS")
REGISTRIES = {ROOT / "psvnet" / "methods" / "__init__.py": ((ROOT / "psvnet" / "methods" / "__init__.py", "METHODS"),
                                                            METHOD_NAMES),
              CONVERTERS[0]: (CONVERTERS, DATASET_NAMES),
              ROOT / "psvdata" / "convert" / "__init__.py": (CONVERTERS, DATASET_NAMES),
              ROOT / "psvdata" / "readers" / "__init__.py": ((ROOT / "psvdata" / "readers" / "__init__.py", "_READERS"),
                                                             DATASET_NAMES)}


def module_file(name: str) -> Path | None:
    """The file of module ``name`` (``pkg/a/b.py`` or ``pkg/a/b/__init__.py``), None when not ours."""
    parts = name.split(".")
    if parts[0] not in PACKAGES:
        return None
    base = ROOT.joinpath(*parts)
    for path in (base.with_suffix(".py"), base / "__init__.py"):
        if path.is_file():
            return path
    return None


def _skipped_nodes(tree: ast.Module, path: Path) -> set[int]:
    """ids of nodes inside a package's PEP 562 ``__getattr__``."""
    if path.name != "__init__.py":
        return set()
    return {id(node) for fn in tree.body if isinstance(fn, ast.FunctionDef) and fn.name == "__getattr__"
            for node in ast.walk(fn)}


@cache
def registry(path: Path) -> dict[str, str]:
    """The table of entries a registry module loads, read statically: entry name -> module."""
    table_path, table_name = REGISTRIES[path][0]
    tree = ast.parse(table_path.read_text())
    table = next(ast.literal_eval(node.value) for node in tree.body
                 if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == table_name)
    return {name: target.split(":")[0] for name, target in table.items()}


def names_run(cmd: str, patterns: tuple[re.Pattern, ...]) -> frozenset[str] | None:
    """The entries (methods, datasets) an expanded stage command names, None when it names none."""
    names: set[str] = set()
    for pattern in patterns:
        for match in pattern.finditer(cmd):
            names.update(match.group(1).split(","))
    return frozenset(names) if names else None


def methods_run(cmd: str) -> frozenset[str] | None:
    """The methods an expanded stage command runs, None when it names none (it may load any)."""
    return names_run(cmd, METHOD_NAMES)


def selection(cmd: str) -> tuple[tuple[Path, frozenset[str]], ...]:
    """Per registry, the entries the command runs (registries whose entries it does not name are left out)."""
    return tuple((path, names) for path, (_, patterns) in REGISTRIES.items()
                 if (names := names_run(cmd, patterns)) is not None)


@cache
def direct_imports(path: Path, selected: tuple[tuple[Path, frozenset[str]], ...] = ()) -> frozenset[Path]:
    """Files of our modules that ``path`` imports (see the module docstring); ``selected``: per registry file,
    the entries the stage runs (the registry's strings of the other entries are left out)."""
    tree = ast.parse(path.read_text(), str(path))
    skip = _skipped_nodes(tree, path)
    names: list[str] = []
    loads_by_name = False
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
            loads_by_name |= any(a.name == "importlib" for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.append(node.module)
            names += [f"{node.module}.{a.name}" for a in node.names]  # submodules imported by name
    if loads_by_name:
        strings = [node.value.split(":")[0] for node in ast.walk(tree)
                   if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in skip
                   and MODULE_STRING.match(node.value)]
        for registry_path, entries in selected:
            if path == registry_path:
                table = registry(path)
                strings = [m for m in strings if m not in table.values() or any(table.get(e) == m for e in entries)]
        names += strings
    files = set()
    for name in names:
        parts = name.split(".")
        for k in range(1, len(parts) + 1):  # the packages above run their __init__
            if (f := module_file(".".join(parts[:k]))) is not None:
                files.add(f)
    return frozenset(files - {path})


def import_closure(path: Path, selected: tuple[tuple[Path, frozenset[str]], ...] = ()) -> set[Path]:
    """``path`` and every file of ours it imports, transitively (``selected``: see :func:`direct_imports`)."""
    seen, todo = set(), [path]
    while todo:
        current = todo.pop()
        if current not in seen:
            seen.add(current)
            todo += direct_imports(current, selected)
    return seen


def command_module(cmd: str) -> Path:
    """``psvnet train --x ...`` -> the file of the module that implements the ``train`` command."""
    cli, name = cmd.split()[:2]
    table = {"psvdata": "psvdata.cli", "psvnet": "psvnet.cli"}[cli]
    tree = ast.parse(module_file(table).read_text())
    commands = next(ast.literal_eval(node.value) for node in tree.body
                    if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "COMMANDS")
    return module_file(commands[name].split(":")[0])


@cache
def _expanded() -> tuple[tuple[str, str, tuple[str, ...]], ...]:
    from dvc.repo import Repo

    with Repo(str(ROOT)) as repo:
        return tuple((stage.addressing.rsplit(":", 1)[-1], " ".join(str(stage.cmd).split()),
                      tuple(str(d.def_path) for d in stage.deps)) for stage in repo.index.stages)


def stages() -> dict[str, tuple[str, list[str]]]:
    """stage name (every matrix / foreach item, as DVC expands it) -> (command, code dependencies)."""
    return {name: (cmd, [d for d in deps if d.split("/")[0] in PACKAGES]) for name, cmd, deps in _expanded()}


def test_every_stage_depends_on_the_code_it_imports() -> None:
    missing = {}
    for name, (cmd, deps) in stages().items():
        covered = [ROOT / d for d in deps]
        needed = import_closure(command_module(cmd), selection(cmd))
        lacking = sorted(str(f.relative_to(ROOT)) for f in needed
                         if not any(f == c or c in f.parents for c in covered))
        if lacking:
            missing[name] = lacking
    assert missing == {}, f"dvc.yaml stages lack code deps (stage: files): {missing}"


def test_closure_sees_registry_strings_and_lazy_imports(tmp_path: Path) -> None:
    train = import_closure(module_file("psvnet.cli.train"))
    rel = {str(f.relative_to(ROOT)) for f in train}
    # the methods are loaded by name from the registry; train imports the loop inside the command body
    assert {"psvnet/methods/psv.py", "psvnet/methods/sne.py", "psvnet/methods/off.py", "psvnet/train.py",
            "psvnet/train_config.py", "psvdata/prior.py", "psvnet/resample.py"} <= rel
    # psvnet.Predictor is a PEP 562 export: training never imports the inference API or the planner
    assert "psvnet/api.py" not in rel and not any(r.startswith("psvnet/planner/") for r in rel)


def test_a_missing_dependency_is_reported(monkeypatch) -> None:
    real = stages()
    name = next(n for n, (cmd, _) in real.items() if cmd.startswith("psvnet train"))
    cmd, deps = real[name]
    monkeypatch.setitem(globals(), "stages", lambda: {name: (cmd, [d for d in deps if d != "psvnet/methods/psv.py"])})
    try:
        test_every_stage_depends_on_the_code_it_imports()
    except AssertionError as exc:
        assert "psvnet/methods/psv.py" in str(exc)
    else:
        raise AssertionError("a stage without psvnet/methods/psv.py passed the dependency check")


def test_one_methods_stages_never_depend_on_another_methods_networks() -> None:
    families = {"psv": "psv", "psvx": "psv", "sne": "sne", "off": "off"}
    checked, leaks = 0, {}
    for name, (cmd, deps) in stages().items():
        methods = methods_run(cmd)
        if methods is None:
            continue
        own = {families[m] for m in methods}
        foreign = [d for d in deps if d in ("psvnet/methods", "psvnet/models")
                   or any(d.startswith(f"psvnet/models/{f}") or d == f"psvnet/methods/{f}.py"
                          for f in set(families.values()) - own)]
        checked += 1
        if foreign:
            leaks[name] = foreign
    assert checked >= 80 and leaks == {}, leaks


def test_one_datasets_conversion_never_depends_on_another_datasets_reader_or_converter() -> None:
    datasets = ("kitti", "cityscapes", "orfd", "indoor")
    convert = {name: deps for name, (_, deps) in stages().items() if name.startswith("convert@")}
    assert len(convert) == len(datasets)
    for name, deps in convert.items():
        own = name.split("@")[1]
        foreign = [d for d in deps if d in ("psvdata/readers", "psvdata/convert")
                   or any(d in (f"psvdata/readers/{o}.py", f"psvdata/convert/{o}.py") for o in datasets if o != own)]
        assert foreign == [], (name, foreign)
