"""The wind's gusts (sim/wind.py): the exact Ornstein–Uhlenbeck series of the seeded normals, period by period or
many periods in one compiled call alike."""
import math

import numpy as np

from sim.wind import Wind, WindSpec

SPEC = dict(mean_ned_m_s=(1.0, -2.0, 0.5), gust_std_m_s=1.5, gust_corr_s=2.0)


def test_the_gusts_are_the_ou_recurrence_of_the_seeded_normals_across_blocks():
    dt, periods = 0.002, 1500  # 4500 normals: past the first block of 3000
    z = np.random.default_rng(7 + 104729).standard_normal(6000).tolist()  # the stream Wind draws from
    a = math.exp(-dt / SPEC["gust_corr_s"])
    b = math.sqrt(1.0 - a * a)
    unit, expected = z[:3], []
    for k in range(periods):
        unit = [a * unit[i] + b * z[3 + 3 * k + i] for i in range(3)]
        expected.append(tuple(m + SPEC["gust_std_m_s"] * u for m, u in zip(SPEC["mean_ned_m_s"], unit)))
    wind = Wind(WindSpec(**SPEC), seed=7)
    assert [wind.advance(dt) for _ in range(periods)] == expected


def test_a_call_of_many_periods_draws_what_one_call_a_period_does():
    one, many = Wind(WindSpec(**SPEC), seed=3), Wind(WindSpec(**SPEC), seed=3)
    rows = np.empty((1001, 3))
    for count in (1, 7, 999, 40):  # the third crosses the normals' block
        now = one.velocity_ned_m_s
        expected = [one.advance(0.002) for _ in range(count)]
        many.advance_periods(0.002, rows, count)
        assert tuple(rows[0]) == now and [tuple(r) for r in rows[1:count + 1].tolist()] == expected
        assert many.velocity_ned_m_s == one.velocity_ned_m_s
        assert many.advance(0.002) == one.advance(0.002)  # and on, period by period
