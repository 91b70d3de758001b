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


# --- the verdict: ok (tracks) or lost, on analytic error traces -----------------------------

from gpi_cosim.sim import verdict as verdicts  # noqa: E402

RUN = np.linspace(0.0, 3.0, 3001)  # a 3 s run sampled at 1 ms, like the robustness study


@pytest.mark.parametrize("rate", [0.5, 2.0, 8.0])
@pytest.mark.parametrize("frequency", [0.0, 3.0])
@pytest.mark.parametrize("tolerance", [1e-3, 0.05, 0.5])
def test_a_decaying_error_is_ok_once_below_the_tolerance(rate, frequency, tolerance):
    # e = a e^{−λt} cos(2π f t) from a = 100 tolerances: it ends below the tolerance
    # exactly when a e^{−3λ} < tolerance (the envelope; cos(2π f 3) = 1 at f = 0 and 3 Hz)
    e = 100 * tolerance * np.exp(-rate * RUN) * np.cos(2 * np.pi * frequency * RUN)
    result = verdicts.verdict(RUN, e, tolerance)
    expected = "ok" if 100 * math.exp(-3 * rate) < 1 else "lost"
    assert result.status == expected, result
    assert result.final_abs_error == pytest.approx(100 * tolerance * math.exp(-3 * rate))
    if expected == "lost":
        assert "not below settle_tolerance" in result.reason


@pytest.mark.parametrize("ratio", [0.3, 0.9, 0.999, 1.0, 1.001, 1.5, 30.0])
@pytest.mark.parametrize("tolerance", [0.01, 0.0628, 0.0942])
def test_a_constant_offset_is_ok_only_below_the_tolerance(ratio, tolerance):
    e = np.where(RUN < 1.0, 0.0, ratio * tolerance)  # a step disturbance's offset
    result = verdicts.verdict(RUN, -e, tolerance)
    assert result.status == ("ok" if ratio < 1 else "lost"), result
    assert result.last_peak == result.previous_peak == pytest.approx(ratio * tolerance)


@pytest.mark.parametrize("fraction", [0.15, 0.5, 0.9])  # final |e| / tolerance: all small
@pytest.mark.parametrize("rate", [0.5, 1.0, 4.0])  # 1/s
def test_an_error_still_growing_at_the_end_is_lost_even_if_small(fraction, rate):
    tolerance = 0.1
    e = fraction * tolerance * np.exp(rate * (RUN - RUN[-1]))  # grows, ends at fraction·tol
    result = verdicts.verdict(RUN, e, tolerance)
    # over windows of 0.3 s the envelope grows by e^{0.3 λ}: 1.16, 1.35, 3.3 > 1.1
    assert math.exp(0.3 * rate) > verdicts.GROWTH_FACTOR
    assert result.status == "lost" and "still growing" in result.reason, result
    assert result.last_peak / result.previous_peak == pytest.approx(math.exp(0.3 * rate),
                                                                   rel=1e-3)
    # the same growth below a tenth of the tolerance is not judged (resolution, round-off)
    assert verdicts.verdict(RUN, e * 0.09 / fraction, tolerance).status == "ok"


@pytest.mark.parametrize("start", [0.0, 1.5, 2.0])
def test_a_linear_drift_is_growth_once_the_window_shows_it(start):
    # e = r (t − start) after start: the windows' peaks are r (T − s) and r (T − w − s)
    drift = np.clip(RUN - start, 0.0, None) * 0.02  # ends at 0.02 to 0.06 rad
    result = verdicts.verdict(RUN, drift, 0.1)
    ratio = (3.0 - start) / (2.7 - start)
    assert result.last_peak / result.previous_peak == pytest.approx(ratio, rel=1e-3)
    assert result.status == ("lost" if ratio > verdicts.GROWTH_FACTOR else "ok")


@pytest.mark.parametrize("amplitude", [0.02, 0.05, 0.09])
def test_a_limit_cycle_below_the_tolerance_is_not_growth(amplitude):
    e = amplitude * np.sin(2 * np.pi * 7.0 * RUN)
    assert verdicts.verdict(RUN, e, 0.1).status == "ok"


@pytest.mark.parametrize("counts", [1024, 4096, 65536])
@pytest.mark.parametrize("seed", range(4))
def test_encoder_quantization_jitter_is_not_growth(counts, seed):
    # |e| of a loop that holds its angle within one encoder count, at random
    quantum = 2 * np.pi / counts
    rng = np.random.default_rng(seed)
    e = quantum * (rng.integers(-2, 3, RUN.size) / 2) * rng.random(RUN.size)
    tolerance = verdicts.default_settle_tolerance(np.pi, -np.pi / 2)
    assert verdicts.verdict(RUN, e, tolerance).status == "ok"


def test_a_step_disturbance_response_converging_to_an_offset_is_ok():
    # GPI with one integral under a step d at 1.8 s: e → offset, first order (τ = 0.2 s)
    offset, tolerance = 0.068, 0.0942
    e = np.where(RUN < 1.8, 0.0, offset * (1 - np.exp(-(RUN - 1.8) / 0.2)))
    assert verdicts.verdict(RUN, e, tolerance).status == "ok"
    assert verdicts.verdict(RUN, e, offset * 0.99).status == "lost"


@pytest.mark.parametrize("initial, final", [(np.pi, -np.pi / 2), (np.pi, 0.0), (0.0, 0.3),
                                            (1.0, 1.0), (-2.0, 2.0), (0.0, 0.4)])
def test_the_default_tolerance_is_two_percent_of_the_maneuver_at_least_a_hundredth(initial,
                                                                                  final):
    expected = max(0.02 * abs(final - initial), 0.01)
    assert verdicts.default_settle_tolerance(initial, final) == pytest.approx(expected)


def test_tail_peaks_are_the_maxima_of_the_last_two_tenths():
    e = RUN**2  # increasing: the peaks are at the windows' ends, T and T − w
    last, previous = verdicts.tail_peaks(RUN, e)
    assert last == pytest.approx(9.0) and previous == pytest.approx(2.7**2)
    assert all(math.isnan(v) for v in verdicts.tail_peaks(RUN[:2], e[:2]))
    assert verdicts.verdict(RUN[:2], e[:2], 10.0).status == "ok"  # too short to judge


def test_the_rms_of_a_single_instant_is_its_magnitude():
    assert metrics.rms_control([0.5], [-2.0]) == 2.0
