"""The shape the code keeps: no function in flycam_sitl/ over 80 lines, no module over 400 (issue 8)."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "flycam_sitl"
MAX_FUNCTION_LINES = 80
MAX_MODULE_LINES = 400


def _modules() -> list[Path]:
    return sorted(PACKAGE.rglob("*.py"))


def _long_functions(path: Path, root: Path = PACKAGE.parent) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            n = (node.end_lineno or node.lineno) - node.lineno + 1
            if n > MAX_FUNCTION_LINES:
                out.append(f"{path.relative_to(root)}:{node.lineno} {node.name} ({n} lines)")
    return out


def test_the_package_has_modules() -> None:
    assert len(_modules()) > 50


def test_no_function_longer_than_80_lines() -> None:
    long = [f for p in _modules() for f in _long_functions(p)]
    assert not long, "functions over 80 lines:\n" + "\n".join(long)


def test_no_module_longer_than_400_lines() -> None:
    big = [f"{p.relative_to(PACKAGE.parent)} ({n} lines)" for p in _modules()
           if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES]  # fmt: skip
    assert not big, "modules over 400 lines:\n" + "\n".join(big)


def test_the_checker_sees_a_long_function(tmp_path: Path) -> None:
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES))
    p = tmp_path / "probe.py"
    p.write_text(f"def short():\n    return 1\n\n\ndef long():\n{body}\n")
    assert _long_functions(p, tmp_path) == [f"probe.py:5 long ({MAX_FUNCTION_LINES + 1} lines)"]
