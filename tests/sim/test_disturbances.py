"""ρ(t) served in blocks equals ρ computed period by period, also across jumps in time and at a step's edge."""
import math

import numpy as np
import pytest

from sim.disturbances import BLOCK, Disturbance


class PerPeriod:
    """The definition: sines, then steps, then the OU process x = a x + b σ z, one period per call, with
    the same seeded normals (drawn 3000 at a time, consumed x, y, z)."""

    def __init__(self, d: Disturbance):
        self.d, self.rng, self.ou, self.normals = d, np.random.default_rng(d.seed), [0.0] * 3, iter(())

    def normal(self):
        try:
            return next(self.normals)
        except StopIteration:
            self.normals = iter(self.rng.standard_normal(3000).tolist())
            return next(self.normals)

    def advance(self, t_s, dt_s):
        rho = [0.0, 0.0, 0.0]
        for s in self.d.sines:
            value = math.sin(2 * math.pi * s["freq_hz"] * t_s + s.get("phase_rad", 0.0))
            rho = [r + a * value for r, a in zip(rho, s["amplitude"])]
        for s in self.d.steps:
            if t_s >= s["t_s"]:
                rho = [r + v for r, v in zip(rho, s["value"])]
        if any(self.d.random_std):
            a = math.exp(-dt_s / self.d.random_corr_s)
            b = math.sqrt(1.0 - a * a)
            for i in range(3):
                self.ou[i] = a * self.ou[i] + b * self.d.random_std[i] * self.normal()
                rho[i] += self.ou[i]
        return rho


SPEC = dict(sines=[{"amplitude": [0.25, 0.2, 0.15], "freq_hz": 0.5}, {"amplitude": [0.08] * 3, "freq_hz": 2.3}],
            steps=[{"t_s": 1.36, "value": [0.1, 0.0, -0.1]}], random_std=(0.05, 0.05, 0.05), random_corr_s=0.5,
            seed=3)


@pytest.mark.parametrize("times", [
    [k * 0.002 for k in range(3 * BLOCK + 7)],  # consecutive periods across block ends
    [k * 0.002 for k in range(10)] + [k * 0.002 for k in range(800)],  # a jump back to t = 0
    [k * 0.002 for k in range(300)] + [2.0 + k * 0.004 for k in range(300)],  # a jump and another period
], ids=["consecutive", "jump-back", "new-period"])
def test_blocks_equal_the_per_period_definition(times):
    served, reference = Disturbance(**SPEC), PerPeriod(Disturbance(**SPEC))
    for t in times:
        dt = 0.004 if t >= 2.0 else 0.002
        got, want = served.advance(t, dt), reference.advance(t, dt)
        assert np.allclose(got, want, rtol=0, atol=1e-12), (t, got, want)


def test_a_step_switches_on_at_its_own_period():
    d = Disturbance(steps=[{"t_s": 1.36, "value": [1.0, 0.0, 0.0]}])
    on = [d.advance(k * 0.002, 0.002)[0] for k in range(1000)]
    assert on.index(1.0) == 680 and set(on[:680]) == {0.0} and set(on[680:]) == {1.0}


def test_the_compiled_ou_filter_is_scipy_s_lfilter_bit_for_bit():
    """`physics.ou_filter` replaced scipy.signal.lfilter (whose import took a second at every sim start with
    a random disturbance): the same recursion in the same operations, so the same numbers to the last bit."""
    from scipy.signal import lfilter

    from sim import physics

    rng = np.random.default_rng(7)
    for _ in range(20):
        z = rng.standard_normal((500, 3))
        a = math.exp(-0.002 / rng.uniform(0.05, 2.0))
        gain, x0 = math.sqrt(1.0 - a * a) * rng.uniform(0.0, 2.0, 3), rng.standard_normal(3)
        out = np.empty((500, 3))
        physics.ou_filter(z, a, gain, a * x0, out)
        for i in range(3):
            assert np.array_equal(out[:, i], lfilter([gain[i]], [1.0, -a], z[:, i], zi=[a * x0[i]])[0])


def test_advance_periods_serves_what_advance_gives_period_by_period():
    """A block's rows at a time (the in-process loop's compiled runs): the same values bit for bit, across
    block ends and a step's edge, after periods already served one by one."""
    served, reference = Disturbance(**SPEC), Disturbance(**SPEC)
    for k in range(7):
        assert served.advance(k * 0.002, 0.002) == reference.advance(k * 0.002, 0.002)
    first = 7
    for count in (1, 600, 2 * BLOCK + 3, 40):
        rows = np.zeros((count, 3))
        served.advance_periods(first, 0.002, rows)
        want = [reference.advance((first + k) * 0.002, 0.002) for k in range(count)]
        assert rows.tolist() == [list(w) for w in want]
        first += count
    assert served.advance(first * 0.002, 0.002) == reference.advance(first * 0.002, 0.002)  # left where it was
