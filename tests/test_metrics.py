"""Each metric against its value computed by hand on an analytic trace."""

import math

import numpy as np
import pytest

from gpi_cosim.sim import metrics

T = np.linspace(0.0, 10.0, 200001)
E = np.exp(-T)  # e(t) = e^{-t}


def test_integral_metrics_of_a_decaying_exponential():
    tail = math.exp(-10)
    assert metrics.iae(T, E) == pytest.approx(1 - tail, rel=1e-8)
    assert metrics.ise(T, E) == pytest.approx((1 - tail**2) / 2, rel=1e-8)
    # ∫ t e^{-t} dt from 0 to 10 = 1 − 11 e^{-10}
    assert metrics.itae(T, E) == pytest.approx(1 - 11 * tail, rel=1e-8)
    assert metrics.iae(T, -E) == metrics.iae(T, E)


def test_extreme_and_final_errors():
    assert metrics.max_abs_error(-E) == 1.0
    assert metrics.final_abs_error(-E) == pytest.approx(math.exp(-10))


def test_settling_time_is_where_the_exponential_leaves_the_band():
    assert metrics.settling_time(T, E, band=0.01) == pytest.approx(math.log(100), abs=1e-6)
    # after an event at t = 1: e^{-t} = 0.01 at ln 100, so recovery takes ln 100 − 1
    assert metrics.settling_time(T, E, 0.01, after=1.0) == pytest.approx(math.log(100) - 1,
                                                                          abs=1e-6)
    assert metrics.settling_time(T, E, band=2.0) == 0.0
    assert metrics.settling_time(T, E, band=1e-6) == math.inf


def test_control_metrics_of_a_sine():
    u = 2.0 * np.sin(2 * np.pi * T)  # RMS of A sin over whole periods is A/√2
    assert metrics.peak_abs_control(u) == pytest.approx(2.0, rel=1e-9)
    assert metrics.rms_control(T, u) == pytest.approx(2.0 / math.sqrt(2), rel=1e-8)


def test_time_in_saturation_of_a_clipped_ramp():
    t = np.linspace(0.0, 4.0, 4001)
    u = np.clip(t - 2.0, -1.0, 1.0)  # at −1 on [0, 1], at +1 on [3, 4]
    assert metrics.time_in_saturation(t, u, (-1.0, 1.0)) == pytest.approx(2.0, abs=2e-3)


def test_peak_wheel_speed():
    assert metrics.peak_abs(np.array([1.0, -850.0, 700.0])) == 850.0


def test_the_registry_gives_keys_units_labels_and_values():
    u = np.cos(T)
    values = metrics.trace_metrics(T, E, u)
    assert tuple(values) == metrics.METRIC_KEYS == tuple(metrics.METRICS)
    assert metrics.metric_unit("iae") == "rad·s" and metrics.metric_unit("rms_control") == "N·m"
    assert metrics.metric_unit("iae", "V") == "rad·s"
    assert metrics.metric_unit("peak_abs_control", "V") == "V"
    assert metrics.METRIC_LABELS["max_abs_error"] == "max |e|"
    assert values["iae"] == metrics.iae(T, E)
    assert values["max_abs_error"] == metrics.max_abs_error(E)
    assert values["rms_control"] == metrics.rms_control(T, u)
