"""The library is a one-way stack of layers; these tests keep it so."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
LIB = REPO / "selftof"

# Lower number = lower layer. A module may import its own subpackage and any lower layer.
# types/errors -> config -> io, geometry -> data, models, losses, evaluation
#   -> train, inference, sim -> viz -> selftof_cli
RANK = {
    "_version": 0,
    "types": 0,
    "errors": 0,
    "config": 1,
    "device": 1,
    "io": 2,
    "geometry": 2,
    "data": 3,
    "models": 3,
    "losses": 3,
    "evaluation": 3,
    "train": 4,
    "inference": 4,
    "sim": 4,
    "viz": 5,
}
FORBIDDEN_IN_LIB = {"click", "rich", "selftof_cli", "tqdm"}


def _part(path: Path) -> str:
    rel = path.relative_to(LIB)
    return rel.parts[0].removesuffix(".py") if len(rel.parts) > 1 or rel.stem != "__init__" else ""


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.extend(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.append(node.module)
    return names


def test_every_library_part_has_a_layer() -> None:
    parts = {_part(p) for p in LIB.rglob("*.py")} - {""}
    assert parts <= set(RANK), f"give these a layer in RANK: {sorted(parts - set(RANK))}"


def test_library_never_imports_the_ui() -> None:
    offenders = [
        f"{p.relative_to(REPO)} imports {name}"
        for p in LIB.rglob("*.py")
        for name in _imports(p)
        if name.split(".")[0] in FORBIDDEN_IN_LIB
    ]
    assert not offenders, offenders


def test_lower_layers_never_import_higher_ones() -> None:
    offenders = []
    for path in LIB.rglob("*.py"):
        own = _part(path)
        if not own:
            continue
        for name in _imports(path):
            top = name.split(".")
            if top[0] != "selftof" or len(top) < 2:
                continue
            target = top[1]
            if target == own or target not in RANK:
                continue
            if RANK[target] >= RANK[own]:
                offenders.append(f"{path.relative_to(REPO)} ({own}) imports selftof.{target}")
    assert not offenders, offenders


def test_only_viz_imports_rerun() -> None:
    offenders = [
        str(p.relative_to(REPO))
        for p in LIB.rglob("*.py")
        if _part(p) != "viz" and any(n.split(".")[0] == "rerun" for n in _imports(p))
    ]
    assert not offenders, offenders


def test_help_imports_neither_torch_nor_rerun() -> None:
    code = (
        "import sys\n"
        "from click.testing import CliRunner\n"
        "from selftof_cli.main import cli\n"
        "r = CliRunner().invoke(cli, ['--help'])\n"
        "assert r.exit_code == 0, r.output\n"
        "heavy = sorted(m for m in ('torch', 'rerun', 'cv2') if m in sys.modules)\n"
        "print(','.join(heavy))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO
    )
    assert out.stdout.strip() == "", f"`selftof --help` imported: {out.stdout.strip()}"
