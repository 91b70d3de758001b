"""The exported controller's gain descriptions carry each gain's unit, 1/s^(N−j) for k_j."""

import math
import re

import numpy as np
import pytest

from gpi_cosim.control import ControllerOptions, GPIController
from gpi_cosim.export.declaration import PlantSignals, variables
from gpi_cosim.models import FlexibleJoint, SingleLink
from gpi_cosim.trajectory import SmoothStep

SIGNALS = PlantSignals(output_unit="rad", input_unit="N.m", derivative_units=(),
                       output=(1.0, 0.0), derivatives=(), input=(1.0, 0.0))


def _gains(degree: int, bandwidth: float) -> list[float]:
    """``(k_{N−1}, …, k_0)`` of p(s) = (s + bandwidth)^N."""
    return list(np.poly([-bandwidth] * degree)[1:])


def _described_exponents(model, degree: int, bandwidth: float) -> dict[int, int]:
    controller = GPIController(model, _gains(degree, bandwidth),
                               ControllerOptions(sample_period=1e-3))
    declared = variables(controller, SmoothStep(0.0, 1.0, 0.0, 1.0), SIGNALS, False, "N.m")
    exponents = {}
    for var in declared:
        if re.fullmatch(r"k\d+", var.name):
            match = re.search(r"\[1/s\^(\d+)\]", var.description)
            assert match, var.description
            exponents[int(var.name[1:])] = int(match.group(1))
    return exponents


@pytest.mark.parametrize("model, integrals", [(SingleLink(), m) for m in range(4)]
                         + [(FlexibleJoint(I=0.03, J=0.004, K=7.0), m) for m in (0, 1, 3)])
def test_gain_k_j_is_in_one_over_s_to_the_n_minus_j(model, integrals):
    degree = model.order + integrals
    exponents = _described_exponents(model, degree, 3.0)
    assert sorted(exponents) == list(range(degree))
    # k_j scales as bandwidth^(N−j): doubling every pole doubles a 1/s^(N−j) gain 2^(N−j)
    # times, whatever the description says.
    ratio = np.array(_gains(degree, 6.0)) / np.array(_gains(degree, 3.0))
    for i, factor in enumerate(ratio):
        j = degree - 1 - i
        assert exponents[j] == round(math.log2(factor)) == degree - j
