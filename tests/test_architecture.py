"""Where things live: the package's import graph has no cycles (function-level imports included), and
``undemon.kitti`` is KITTI formats only (no torch Dataset, no Lightning, nothing of the project above it)."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = SRC / "undemon"


def _modules() -> dict[str, Path]:
    mods = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(SRC).with_suffix("").parts
        mods[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return mods


def _imports(name: str, path: Path) -> set[str]:
    """Every module ``name`` imports, anywhere in the file (absolute names, relative ones resolved)."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                head = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*head, base] if base else head)
            out.add(base)
            out.update(f"{base}.{alias.name}" for alias in node.names)
    return out


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        edges = set()
        for target in _imports(name, path):
            while target and target not in mods:
                target = target.rpartition(".")[0]
            if target and target != name and not name.startswith(target + "."):
                edges.add(target)
        graph[name] = edges
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return found


def test_the_package_imports_without_cycles() -> None:
    graph = _graph()
    assert "undemon.kitti.lidar" in graph and "undemon.config" in graph  # the walk saw the package
    assert _cycles(graph) == []


def test_the_cycle_finder_finds_a_cycle() -> None:
    # The check above must be able to fail.
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_kitti_is_formats_only() -> None:
    mods = _modules()
    kitti = {name: path for name, path in mods.items() if name.startswith("undemon.kitti")}
    assert {
        "undemon.kitti.calib",
        "undemon.kitti.splits",
        "undemon.kitti.files",
        "undemon.kitti.layout",
    } <= set(kitti)
    allowed_project = ("undemon.kitti", "undemon.errors", "undemon.io")
    for name, path in kitti.items():
        imports = _imports(name, path)
        forbidden = [
            i
            for i in imports
            if i.startswith(("torch.utils.data", "lightning", "pytorch_lightning"))
            or (i.startswith("undemon") and not i.startswith(allowed_project))
        ]
        assert not forbidden, f"{name} imports {forbidden}"


def test_composing_a_config_imports_no_torch() -> None:
    # Composing a config (and --help) stays fast: torch is imported only where a value is checked.
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from hydra import compose, initialize_config_dir\n"
        "from undemon.resolvers import register_configs\n"
        "register_configs()\n"
        f"with initialize_config_dir(config_dir={str(SRC.parent / 'conf')!r}, version_base='1.3'):\n"
        "    compose('train', overrides=['experiment=smoke'])\n"
        "print('torch' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# ------------------------------------------------------------------------- dataset choice by class
#: Names of datasets and of the modes that once chose them.
DATASET_NAMES = frozenset({"raw", "eigen", "kitti_stereo", "stereo2015", "odometry", "stereo_folder"})
#: Where those names are data, not a choice: the KITTI split-line kinds and layouts (``undemon.kitti``)
#: and the synthetic world, which writes one tree per layout.
NAME_HOMES = ("undemon.kitti", "undemon.synth")


def _names_in(node: ast.AST) -> set[str]:
    """The dataset names among a node's string constants (itself, or the items of a tuple/list/set)."""
    items = node.elts if isinstance(node, (ast.Tuple, ast.List, ast.Set)) else [node]
    return {i.value for i in items if isinstance(i, ast.Constant) and i.value in DATASET_NAMES}


def dataset_name_chains(source: str) -> list[str]:
    """``line: code`` of every comparison of a value with a dataset name (``mode == "odometry"``,
    ``mode not in ("odometry", "stereo_folder")``), every ``match`` case on one, and every list of two or
    more of them or mapping keyed by them (``DATA_MODES = ("raw", ...)``, ``{"odometry": ..., ...}``): the
    choice of a dataset spelled as a string chain instead of read from the dataset class."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Compare):
            hit = any(_names_in(n) for n in (node.left, *node.comparators))
        elif isinstance(node, ast.MatchValue):
            hit = bool(_names_in(node.value))
        elif isinstance(node, ast.Dict):
            hit = len({k.value for k in node.keys if isinstance(k, ast.Constant)} & DATASET_NAMES) >= 2
        elif isinstance(node, (ast.Tuple, ast.List, ast.Set)):
            hit = len(_names_in(node)) >= 2
        else:
            continue
        if hit:
            found.append(f"{node.lineno}: {ast.get_source_segment(source, node)}")
    return found


def test_no_dataset_choice_by_name_outside_its_home() -> None:
    """Which dataset, which validation metric, which baseline, which protocol's data: read from the
    dataset class (``data.dataset._target_``, ``ground_truth_kinds``, ``synthetic_tree``), never from a
    list of names."""
    offenders = {
        name: chains
        for name, path in _modules().items()
        if not name.startswith(NAME_HOMES) and (chains := dataset_name_chains(path.read_text()))
    }
    assert offenders == {}


def test_the_chain_finder_finds_chains() -> None:
    # The check above must be able to fail.
    source = (
        'if cfg.mode == "stereo_folder":\n    pass\n'
        'ok = mode not in ("odometry", "stereo_folder")\n'
        'MONITORS = {"odometry": "val/ate", "stereo_folder": "val/recon"}\n'
        'match mode:\n    case "raw":\n        pass\n'
        'MODES = ("raw", "odometry")\n'
        'fine = kind == "depth" or {"depth": 1, "poses": 2} or ("garg", "eigen")\n'
    )
    found = [line.split(":")[0] for line in dataset_name_chains(source)]
    assert sorted(set(found), key=int) == ["1", "3", "4", "6", "8"]
