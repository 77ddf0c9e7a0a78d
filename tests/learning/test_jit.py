"""wamrt.learning.jit: numba only where the process may create executable memory, else the numpy paths."""

from __future__ import annotations

import subprocess
import sys

import pytest

from wamrt.learning import jit


def test_this_process_may_compile():
    assert jit.executable_memory_allowed()


@pytest.mark.parametrize("value", ["1", "yes"])
def test_wamrt_no_jit_turns_numba_off(value: str):
    code = (
        "from wamrt.learning import batch, jit; from wamrt.task import task; import numpy as np;"
        "m = batch.task_model(task('single')); theta = batch.initial_mean(m)[:, None];"
        "assert jit.numba_module() is None and batch._compiled() is None;"
        "print(batch.evaluate_params(m, theta)[1][0])"
    )
    env = {"WAMRT_NO_JIT": value, "PATH": "/usr/bin:/bin"}
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert float(r.stdout) == 2.0  # the straight line knocks both bottles, on the numpy path
