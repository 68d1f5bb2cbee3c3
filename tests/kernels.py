"""What the tests of the compiled kernels share: a script run compiled and interpreted, and the check that a
kernel with explicit signatures cannot compile again."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def script_output(script: str, jit: bool):
    """The last stdout line of `script` (JSON) run from the checkout with Numba's JIT on or off."""
    env = {**os.environ, "NUMBA_DISABLE_JIT": "0" if jit else "1"}
    done = subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def assert_compiled_once(*kernels) -> None:
    """Explicit signatures: loaded at import, never recompiled for other argument types."""
    if os.environ.get("NUMBA_DISABLE_JIT") == "1":
        pytest.skip("JIT disabled")
    for kernel in kernels:
        assert len(kernel.signatures) == 1 and not kernel._can_compile, kernel
