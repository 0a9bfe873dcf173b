"""CCMPC_BLAS_THREADS: OpenBLAS's threads set by importing the solver, before numpy loads."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PROBE = (
    "import os, sys, solver; "
    "print(os.environ.get('OPENBLAS_NUM_THREADS', '-'), 'numpy' in sys.modules)"
)


def _probe(**env: str) -> subprocess.CompletedProcess[str]:
    base = {
        k: v
        for k, v in os.environ.items()
        if k not in ("CCMPC_BLAS_THREADS", "OPENBLAS_NUM_THREADS")
    }
    base["PYTHONPATH"] = str(ROOT)
    return subprocess.run(
        [sys.executable, "-c", PROBE],
        env={**base, **env},
        capture_output=True,
        text=True,
        check=False,
        cwd=ROOT,
    )


@pytest.mark.parametrize(
    ("env", "threads"),
    [
        ({}, "1"),  # the default
        ({"CCMPC_BLAS_THREADS": ""}, "1"),  # empty: as unset
        ({"CCMPC_BLAS_THREADS": "2"}, "2"),
        ({"CCMPC_BLAS_THREADS": "0"}, "-"),  # OpenBLAS's own default
        ({"OPENBLAS_NUM_THREADS": "3"}, "3"),  # set by the caller: kept
        ({"CCMPC_BLAS_THREADS": "1", "OPENBLAS_NUM_THREADS": "4"}, "4"),
    ],
)
def test_the_setting_reaches_openblas_before_numpy(env: dict[str, str], threads: str) -> None:
    r = _probe(**env)
    assert r.returncode == 0, r.stderr
    # importing the solver package loads no numpy: whatever imports numpy later reads the value
    assert r.stdout.split() == [threads, "False"]


@pytest.mark.parametrize("bad", ["two", "-1", "1.5"])
def test_a_bad_value_names_the_setting(bad: str) -> None:
    r = _probe(CCMPC_BLAS_THREADS=bad)
    assert r.returncode != 0
    assert "CCMPC_BLAS_THREADS must be a whole number >= 0" in r.stderr
    assert repr(bad) in r.stderr


def test_a_spawned_worker_inherits_it_after_numpy_loaded_in_the_parent() -> None:
    """The service imports numpy before the solver; its spawned workers start with the
    setting in their environment, before their own numpy loads."""
    script = (
        "import multiprocessing as mp, os, numpy, solver\n"
        "if __name__ == '__main__':\n"
        "    p = mp.get_context('spawn').Process(target=os.system,\n"
        "        args=('echo child $OPENBLAS_NUM_THREADS',))\n"
        "    p.start(); p.join()\n"
    )
    base = {
        k: v
        for k, v in os.environ.items()
        if k not in ("CCMPC_BLAS_THREADS", "OPENBLAS_NUM_THREADS")
    }
    r = subprocess.run(
        [sys.executable, "-c", script],
        env={**base, "PYTHONPATH": str(ROOT), "CCMPC_BLAS_THREADS": "1"},
        capture_output=True,
        text=True,
        check=False,
        cwd=ROOT,
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["child", "1"]
