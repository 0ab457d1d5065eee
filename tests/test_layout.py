"""The house rules, read from the code's imports (docs/architecture.md, "Who may import
whom"): the control maths imports no I/O, the vehicle reaches into the controller's
package only through ``common``, ``common`` leans on nothing above it, and the batch
experiments are imported by nothing but the command line (and the sweeps that run them)."""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
IO_MODULES = {
    "asyncio",
    "socket",
    "selectors",
    "subprocess",
    "os",
    "io",
    "pathlib",
    "csv",
    "json",
    "tomllib",
    "time",
    "threading",
    "matplotlib",
    "pymavlink",
    "mavsdk",
    "tqdm",
}


def imports(path: Path) -> list[tuple[str, bool]]:
    """(module, only under TYPE_CHECKING) for every import in a file."""
    tree = ast.parse(path.read_text())
    typing_only: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for sub in ast.walk(node):
                typing_only.add(id(sub))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, id(node) in typing_only) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.module, id(node) in typing_only))
    return out


def files(folder: str) -> list[Path]:
    return sorted((REPO / folder).rglob("*.py"))


def test_control_maths_imports_no_io() -> None:
    allowed = ("quadmrac_offboard.control", "quadmrac_offboard.common.jit")
    allowed_typing = ("quadmrac_offboard.common.config",)
    bad = []
    for f in files("quadmrac_offboard/control"):
        for mod, typing_only in imports(f):
            top = mod.split(".")[0]
            if top in IO_MODULES:
                bad.append((f.name, mod))
            elif top == "quadmrac_offboard" and not mod.startswith(allowed):
                if not (typing_only and mod.startswith(allowed_typing)) and mod != (
                    "quadmrac_offboard.common.errors"
                ):
                    bad.append((f.name, mod))
            elif top == "sim_bridge":
                bad.append((f.name, mod))
    assert not bad, bad


def test_the_vehicle_imports_only_common() -> None:
    bad = [
        (f.name, mod)
        for f in files("sim_bridge")
        for mod, _ in imports(f)
        if mod.startswith("quadmrac_offboard") and not mod.startswith("quadmrac_offboard.common")
    ]
    assert not bad, bad


def test_common_leans_on_nothing_above_it() -> None:
    bad = [
        (f.name, mod)
        for f in files("quadmrac_offboard/common")
        for mod, _ in imports(f)
        if (mod.startswith("quadmrac_offboard") and not mod.startswith("quadmrac_offboard.common"))
        or mod.startswith("sim_bridge")
    ]
    assert not bad, bad


def test_experiments_are_imported_only_by_the_command_line() -> None:
    users = {
        f.relative_to(REPO).as_posix()
        for f in files("quadmrac_offboard")
        if "experiments" not in f.parts and "cli" not in f.parts and "sweep" not in f.parts
        for mod, _ in imports(f)
        if mod.startswith("quadmrac_offboard.experiments")
    }
    # beside the command line (cli/) and the sweeps (sweep/: batch runs on Dask), only
    # the notebook API may
    assert users <= {"quadmrac_offboard/api.py"}, users
