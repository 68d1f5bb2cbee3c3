"""'No fault diagnosis': the controller package imports nothing from the simulator and takes no fault input."""
import ast
import inspect
import re
from pathlib import Path

import autopilot
from autopilot.control import PaperFtc, RelaxedFtc, SmcBaseline, WlsFtc

PACKAGE = Path(autopilot.__file__).parent


def _imports(path: Path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            yield node.module


def test_autopilot_never_imports_the_simulator_or_gcs():
    for path in PACKAGE.rglob("*.py"):
        for module in _imports(path):
            assert module.split(".")[0] not in ("sim", "gcs_tools"), f"{path} imports {module}"


def test_controller_step_sees_only_attitude_rates_and_setpoint():
    for cls in (PaperFtc, WlsFtc, SmcBaseline, RelaxedFtc):
        params = list(inspect.signature(cls.step).parameters)
        assert params == ["self", "eta", "omega", "sp", "dt_s"], cls


def test_the_autopilot_relays_injection_without_reading_it():
    """The loop forwards MAV_CMD_INJECT_FAILURE to the sim; no fault state exists on the autopilot side:
    the law is stepped on the estimated attitude, rates and the set-point only."""
    from autopilot import flight_stack, loop

    stack = inspect.getsource(flight_stack)
    assert "self.controller.step(self.eta, self.omega, sp, dt_s)" in stack
    for source in (inspect.getsource(loop), stack):
        assert "Fault" not in source and "servo_angle" not in source and not re.search(r"\bfaults?\b", source)
