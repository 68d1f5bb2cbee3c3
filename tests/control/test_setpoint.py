"""The attitude set-point's two constructors."""
import numpy as np

from autopilot.control import AttitudeSetpoint


def test_of_floats_is_the_constructor_on_floats():
    """A kernel's float results make the same set-point either way; the constructor converts what is not a float
    (an int or a numpy float would make Numba compile another version mid-flight), `of_floats` keeps it as given."""
    values = ((0.1, -0.2, 0.3), (0.01, 0.02, -0.03), (0.0, 0.5, 0.0), 9.5, (0.0, 0.1, -0.99), (0.0, 0.0, 0.2))
    fast, made = AttitudeSetpoint.of_floats(*values), AttitudeSetpoint(*values[:4], *values[4:])
    assert fast == made and fast.eta_rad is values[0] and fast.thrust_n == 9.5
    converted = AttitudeSetpoint((1, 0, 0), thrust_n=np.float64(2.0))
    assert type(converted.eta_rad[0]) is float and type(converted.thrust_n) is float
