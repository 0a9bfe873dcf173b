"""The controller registry: names, capabilities, and modules that import on their own."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from solver.controllers import (
    CONTROLLERS,
    PLAN_CONTROLLERS,
    MPCController,
    StaticController,
    controllers_where,
    make_controller,
)


def test_registry_names_and_capabilities():
    assert list(CONTROLLERS) == ["static", "bc", "efd", "mpc", "ccmpc"]
    assert controllers_where(uses_forecast=True) == ("mpc", "ccmpc")
    assert controllers_where(optimizer=True) == PLAN_CONTROLLERS == ("mpc", "ccmpc")
    assert controllers_where(chance_constrained=True) == ("ccmpc",)


def test_make_controller_builds_each_by_name(network):
    for name, spec in CONTROLLERS.items():
        ctrl = make_controller(name, network, horizon=6, gamma=0.8)
        assert ctrl.name == name
        assert isinstance(ctrl, MPCController) == spec.optimizer
        if spec.optimizer:
            assert ctrl.steps == 6 and ctrl.settings.gamma == 0.8  # steps: N (horizon: + the tail)
            assert ctrl.settings.chance == spec.chance_constrained
    assert isinstance(make_controller("static", network), StaticController)
    with pytest.raises(ValueError, match="unknown controller 'pid'; choose one of static, bc"):
        make_controller("pid", network)


ROOT = Path(__file__).resolve().parents[2]


def run_python(code: str) -> None:
    """``code`` in a fresh interpreter on the repository (no bytecode written)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    subprocess.run([sys.executable, "-B", "-c", code], check=True, cwd=ROOT, env=env)


MODULES = [
    "solver.qp",
    "solver.qp.settings",
    "solver.qp.data",
    "solver.qp.backends",
    "solver.qp.problem",
    "solver.controllers",
    "solver.controllers.base",
    "solver.controllers.rules",
    "solver.controllers.mpc",
    "solver.controllers.plan",
]


@pytest.mark.parametrize("module", MODULES)
def test_each_module_imports_on_its_own(module):
    """No import cycle: every module imports first in a fresh interpreter."""
    run_python(f"import {module}")


def test_the_qp_does_not_import_the_controllers():
    code = (
        "import sys, solver.qp; "
        "assert not [m for m in sys.modules if m.startswith('solver.controllers')]"
    )
    run_python(code)
