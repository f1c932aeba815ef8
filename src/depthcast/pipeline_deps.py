"""Each DVC stage's code dependencies, derived from what its command imports.

A stage's code is the closure of the modules its command runs: the ``depthcast`` modules it
imports, found statically anywhere in a module (an import inside a function counts: a lazy
import still runs), the packages above each of them, and for a notebook stage the notebook file
and its own imports. ``python -m depthcast deps`` checks ``dvc.yaml`` against these closures;
``--write`` rewrites each stage's ``src/`` and ``notebooks/`` deps to them (the data, run and
result deps are kept as written), so that editing any module a stage runs makes it stale.

Not listed, by design (``EXEMPT``): modules whose edits cannot change a stage's outputs, and
packages whose ``__init__`` holds only a docstring.
"""

from __future__ import annotations

import ast
import shlex
from dataclasses import dataclass
from functools import cache
from pathlib import Path

PKG = "depthcast"
CODE_PREFIXES = ("src/", "notebooks/")

# Modules that no stage lists, and why.
EXEMPT = {
    "src/depthcast/__main__.py": "calls cli.main, in this process or in a stage server's child",
    "src/depthcast/stage_server.py": "an opt-in way of starting a command's process; what the command computes is "
                                     "the same bytes either way (tests/test_pipeline_e2e.py)",
    "src/depthcast/cli.py": "argument parsing and dispatch; a stage's work is in the modules it calls",
    "src/depthcast/config.py": "the schema and presets; the values a stage reads are in params.yaml, which DVC "
                               "tracks key by key",
    "src/depthcast/errors.py": "the one-line error type",
    "src/depthcast/pipeline_deps.py": "this module",
}


@dataclass(frozen=True)
class Tree:
    """Where the sources are: ``root`` (the repository) and ``root / 'src'``."""

    root: Path

    @property
    def src(self) -> Path:
        return self.root / "src"

    def rel(self, path: Path) -> str:
        return path.relative_to(self.root).as_posix()

    def module_file(self, name: str) -> Path | None:
        """``depthcast.a.b`` → its source file (module or package ``__init__``); None if not ours."""
        if name != PKG and not name.startswith(PKG + "."):
            return None
        base = self.src.joinpath(*name.split("."))
        for path in (base.with_suffix(".py"), base / "__init__.py"):
            if path.is_file():
                return path
        return None


@cache
def _is_inert(path: Path) -> bool:
    """A package ``__init__`` that runs nothing: a docstring and ``__version__`` / ``__all__`` only."""
    body = ast.parse(path.read_text()).body
    for node in body:
        if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str):
            continue
        if (isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name)
                and node.targets[0].id in ("__version__", "__all__")):
            continue
        return False
    return path.name == "__init__.py"


@cache
def depth_families(tree: Tree) -> dict[str, str]:
    """``models.registry.FAMILIES`` read statically: family name → the module of its loader."""
    path = tree.src / PKG / "models" / "registry.py"
    for node in ast.parse(path.read_text()).body:
        target = node.target if isinstance(node, ast.AnnAssign) else (node.targets[0] if isinstance(node, ast.Assign)
                                                                       else None)
        if isinstance(target, ast.Name) and target.id == "FAMILIES":
            return {k: v.partition(":")[0] for k, v in ast.literal_eval(node.value).items()}
    raise ValueError(f"{path}: no FAMILIES table")


@cache
def imported_modules(tree: Tree, path: Path, name: str | None) -> frozenset[str]:
    """The ``depthcast`` modules a file imports anywhere in it (``name``: its module, for relative imports).

    ``from pkg import x`` counts ``pkg.x`` when that is a module; ``importlib.import_module`` with a
    literal name counts too, and so does the registry's dynamic import: a call of
    ``load_depth_model`` imports its family's module (every family's, when the name is not a literal).
    """
    package = None
    if name is not None:
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    tree_ast = ast.parse(path.read_text(), filename=str(path))
    return frozenset(_imports_under(tree, tree_ast, package, path, dynamic=True))


def _imports_under(tree: Tree, root: ast.AST, package: str | None, path: Path, dynamic: bool) -> set[str]:
    """The ``depthcast`` modules imported anywhere under the AST node ``root`` (see
    :func:`imported_modules`); ``dynamic=False`` skips the dynamic imports (``import_module``,
    ``load_depth_model``), for a cli handler whose command's arguments name them instead."""
    found: set[str] = set()
    for node in ast.walk(root):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                if package is None:
                    raise ValueError(f"{path}: a relative import outside a package")
                parts = package.split(".")
                mod = ".".join(parts[:len(parts) - node.level + 1] + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            found.add(mod)
            found.update(f"{mod}.{alias.name}" for alias in node.names)
        elif dynamic and isinstance(node, ast.Call):
            func = node.func.attr if isinstance(node.func, ast.Attribute) else getattr(node.func, "id", None)
            literal = node.args[0].value if node.args and isinstance(node.args[0], ast.Constant) else None
            if func == "import_module" and isinstance(literal, str):
                found.add(literal)
            elif func == "load_depth_model":
                families = depth_families(tree)
                found.update([families[literal]] if literal in families else families.values())
    return {m for m in found if tree.module_file(m) is not None}


def closure(tree: Tree, entries: set[str]) -> set[Path]:
    """Source files of the modules ``entries`` import, transitively, with the packages above each."""
    seen: set[str] = set()
    todo = list(entries)
    while todo:
        name = todo.pop()
        path = tree.module_file(name)
        if name in seen or path is None:
            continue
        seen.add(name)
        parts = name.split(".")
        todo.extend(".".join(parts[:i]) for i in range(1, len(parts)))   # importing a.b.c runs a and a.b
        todo.extend(imported_modules(tree, path, name))
    return {tree.module_file(m) for m in seen}


def _handler_imports(tree: Tree, func: str) -> set[str]:
    """The modules the cli handler ``func`` imports (its lazy imports)."""
    path = tree.src / PKG / "cli.py"
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.FunctionDef) and node.name == func:
            return _imports_under(tree, node, PKG, path, dynamic=False)
    raise ValueError(f"cli.py has no handler {func}")


def _ch3_step_module(tree: Tree, step: str) -> str:
    """ch3's run() imports the step's module from its STEPS table (read statically)."""
    init = tree.src / PKG / "experiments" / "ch3" / "__init__.py"
    for node in ast.parse(init.read_text()).body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "STEPS" for t in node.targets):
            steps = ast.literal_eval(node.value)
            return f"{PKG}.experiments.ch3.{steps[step][0]}"
    raise ValueError(f"{init}: no STEPS table")


@cache
def runtime_commands(tree: Tree) -> frozenset[str]:
    """``cli.RUNTIME_COMMANDS`` read statically: the commands whose process ``cli.main`` hands to
    ``depthcast.runtime.apply`` before the stage's work (so that module is part of their code)."""
    path = tree.src / PKG / "cli.py"
    for node in ast.parse(path.read_text()).body:
        if (isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "RUNTIME_COMMANDS"
                                                 for t in node.targets)):
            call = node.value
            if isinstance(call, ast.Call) and call.args:   # frozenset({...})
                call = call.args[0]
            return frozenset(ast.literal_eval(call))
    raise ValueError(f"{path}: no RUNTIME_COMMANDS table")


def entry_points(tree: Tree, cmd: str) -> tuple[set[str], set[Path]]:
    """The ``depthcast`` modules a stage command runs, and the other files it runs as code."""
    argv = shlex.split(cmd)
    if argv[:3] != ["python", "-m", PKG] or len(argv) < 4:
        raise ValueError(f"not a `python -m {PKG} COMMAND` stage: {cmd}")
    command, args = argv[3], [a for a in argv[4:] if not a.startswith("-")]
    modules = _handler_imports(tree, "_" + command.replace("-", "_"))
    if command in runtime_commands(tree):
        modules.add(f"{PKG}.runtime")
    files: set[Path] = set()
    if command == "train":                 # importlib on the chapter argument
        modules.add(f"{PKG}.experiments.{args[0]}")
    elif command == "evaluate":            # the registry imports the --family's loader
        modules.add(depth_families(tree)[argv[argv.index("--family") + 1]])
    elif command == "ch3":
        modules.add(_ch3_step_module(tree, args[0]))
    elif command == "notebook":            # the notebook's own imports run in its kernel
        nb = tree.root / "notebooks" / f"{args[0]}.py"
        files.add(nb)
        modules |= set(imported_modules(tree, nb, None))
    return modules, files


def needed_files(tree: Tree, cmd: str) -> set[str]:
    """The code files (repository-relative) a stage command runs, less the exempt ones."""
    modules, files = entry_points(tree, cmd)
    paths = closure(tree, modules) | files
    return {tree.rel(p) for p in paths if tree.rel(p) not in EXEMPT and not _is_inert(p)}


def covers(dep: str, path: str) -> bool:
    return path == dep or path.startswith(dep.rstrip("/") + "/")


def check(tree: Tree, cmd: str, deps: list[str]) -> tuple[list[str], list[str]]:
    """(needed files the deps miss, code deps that cover no needed file) of one stage."""
    needed = needed_files(tree, cmd)
    code = [d for d in deps if d.startswith(CODE_PREFIXES)]
    missing = sorted(f for f in needed if not any(covers(d, f) for d in code))
    unused = sorted(d for d in code if not any(covers(d, f) for f in needed))
    return missing, unused


@cache
def _code_files(tree: Tree, folder: str) -> frozenset[str]:
    """The code files under ``folder`` that a stage can need (not exempt, not inert)."""
    inside = {tree.rel(p) for p in (tree.root / folder).rglob("*.py")}
    return frozenset(p for p in inside if p not in EXEMPT and not _is_inert(tree.root / p))


def compact(tree: Tree, files: set[str]) -> list[str]:
    """``files`` as deps: a package folder where every code file in it is needed, else the files."""
    out: set[str] = set()
    for f in files:
        parts = f.split("/")
        chosen = f
        for i in range(2, len(parts)):                     # from the top folder down
            folder = "/".join(parts[:i])
            inside = _code_files(tree, folder)
            if folder != "src" and folder != f"src/{PKG}" and inside and inside <= files:
                chosen = folder
                break
        out.add(chosen)
    return sorted(out)


@cache
def dvc_stages(root: Path) -> dict[str, tuple[str, list[str]]]:
    """Every resolved stage (``foreach`` expanded): name → (command, deps as written)."""
    from dvc.repo import Repo

    with Repo(str(root)) as repo:
        return {s.name: (s.cmd, [str(d.def_path) for d in s.deps]) for s in repo.index.stages}


def write(root: Path) -> list[str]:
    """Rewrite dvc.yaml's code deps from the closures; returns the names of the stages changed."""
    from ruamel.yaml import YAML

    tree = Tree(root)
    yaml = YAML()
    yaml.preserve_quotes = True
    yaml.width = 4096
    yaml.indent(mapping=2, sequence=4, offset=2)   # dvc.yaml's own style: "  - item" under a key
    path = root / "dvc.yaml"
    doc = yaml.load(path.read_text())
    resolved = dvc_stages(root)
    changed = []
    for name, stage in doc["stages"].items():
        body = stage["do"] if "foreach" in stage else stage
        cmds = [cmd for addr, (cmd, _) in resolved.items() if addr == name or addr.startswith(name + "@")]
        needed = set().union(*(needed_files(tree, c) for c in cmds))
        new_code = compact(tree, needed)
        if new_code == [str(d) for d in body.get("deps", []) if str(d).startswith(CODE_PREFIXES)]:
            continue
        deps = body.setdefault("deps", [])
        for i in reversed(range(len(deps))):     # in place, so the comments on the other deps stay
            if str(deps[i]).startswith(CODE_PREFIXES):
                del deps[i]
        for i, d in enumerate(new_code):          # code first, then the data, run and result deps
            deps.insert(i, d)
        changed.append(name)
    with open(path, "w") as f:
        yaml.dump(doc, f)
    return changed
