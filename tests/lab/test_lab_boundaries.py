"""The layout's rule, checked on the source: a service never imports another service, nor the lab
(its offline tools live in lab/, which may import them all)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SERVICES = Path(__file__).resolve().parents[2] / "services"
NAMES = sorted(p.name for p in SERVICES.iterdir() if (p / "__init__.py").is_file())


def imported(path: Path) -> set[str]:
    """Every module a file imports, at the top or inside functions."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            if node.module == "stair_grasp":
                out |= {f"stair_grasp.{a.name}" for a in node.names}
    return out


@pytest.mark.parametrize("service", NAMES)
def test_a_service_imports_no_other_service_nor_the_lab(service: str) -> None:
    foreign = {f"stair_grasp.{n}" for n in NAMES if n != service} | {"stair_grasp.lab"}
    found = [
        f"{path.relative_to(SERVICES)}: {name}"
        for path in sorted((SERVICES / service).rglob("*.py"))
        for name in sorted(imported(path))
        if any(name == f or name.startswith(f + ".") for f in foreign)
    ]
    assert not found


def test_the_check_sees_the_services() -> None:
    assert {"simulator", "perception", "grasp_planner", "arm_driver", "api"} <= set(NAMES)
