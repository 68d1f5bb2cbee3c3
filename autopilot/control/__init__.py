"""The pure control core: model, FTC, SMC, allocation, profiles. No I/O, no clocks."""
from .ftc import PaperFtc, WlsFtc
from .output import ControlOutput
from .relaxed import RelaxedFtc
from .profiles import Profile, load_profile
from .setpoint import AttitudeSetpoint
from .smc import SmcBaseline

CONTROLLERS = ("ftc", "smc", "ftc_wls", "ftc_relaxed")
YAW_RELAXING = ("ftc_relaxed",)  # controllers that give up yaw by design when it cannot be held (DESIGN §11)


def make_controller(name: str, profile: Profile):
    """A controller by name, reading its gains by reference from `profile`."""
    if name == "ftc":
        return PaperFtc(profile.airframe, profile.ftc)
    if name == "smc":
        return SmcBaseline(profile.airframe, profile.smc)
    if name == "ftc_wls":
        return WlsFtc(profile.airframe, profile.ftc, profile.allocation.weights)
    if name == "ftc_relaxed":
        return RelaxedFtc(profile.airframe, profile.ftc, profile.allocation.weights, profile.relaxed)
    raise ValueError(f"unknown controller '{name}' (choose from {', '.join(CONTROLLERS)})")


_warm = False
WARM_UP_AIRFRAMES = {"ftc": "paper", "smc": "paper", "ftc_wls": "tri1", "ftc_relaxed": "tri1"}  # one airframe each law
# is valid on, for compiling its kernels


def warm_up() -> None:
    """Compile (or load from Numba's cache) every controller's kernel, the position cascade's and the
    trajectory's, once per process, before any loop runs (the plant's and the estimators' kernels have
    explicit signatures and load at import): no 2 ms step waits for the compiler, whichever controller a
    parameter selects later. A fresh install compiles once (`./run` does it at install; the test session
    first thing)."""
    global _warm
    if _warm:
        return
    _warm = True

    from .position import PositionController, PositionSetpoint
    from .setpoint import feed_forward
    from .trajectory import Trajectory

    still = (0.0, 0.0, 0.0)
    for name, airframe in WARM_UP_AIRFRAMES.items():
        make_controller(name, load_profile(airframe)).step(still, still, AttitudeSetpoint(thrust_n=1.0), 0.002)
    PositionController(load_profile("tri1").airframe).step(still, still, PositionSetpoint(still), 0.01)
    trajectory = Trajectory()
    trajectory.start_leg((1.0, 0.0, -1.0), 1.0)
    trajectory.step(0.01)
    trajectory.hold()
    landing = Trajectory()  # at rest: it descends at once, through the landing's speed schedule
    landing.land()
    landing.step(0.01, 1.0)
    feed_forward(still, still, still, still, 0.002)  # the set-point between position steps (`FlightStack`)


__all__ = ["AttitudeSetpoint", "ControlOutput", "PaperFtc", "WlsFtc", "RelaxedFtc", "SmcBaseline", "Profile",
           "load_profile", "make_controller", "CONTROLLERS", "YAW_RELAXING"]
