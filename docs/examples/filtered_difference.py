# gpi_cosim/control/filtered_difference.py
"""Exact linearization with a first-order filtered backward difference: a controller kind
written the one way, so it runs in the Python loop and exports as an FMU unchanged.

Imports: control.base, control.linearizing.
"""

from gpi_cosim.control.base import ScenarioOption
from gpi_cosim.control.linearizing import LinearizingController


class FilteredDifferenceController(LinearizingController):
    """ŷ' = the backward difference (y_k − y_k−1)/h through a first-order low-pass."""

    scenario_options = {  # read from [controller] by config, validated, passed by name
        "filter_time": ScenarioOption(0.005, "time constant of the filter", "s",
                                      positive=True),
    }

    def __init__(self, model, gains, options, filter_time=0.005):
        super().__init__(model, gains, options)
        self.alpha = options.sample_period / (filter_time + options.sample_period)

    def estimator_layout(self):
        """The memory this kind keeps between samples, after the shared slots."""
        return [("filtered", 1)]

    def derivative_estimates(self, memory, inputs, phase):
        """(ŷ', ŷ'', …): the filtered difference, then zeros; phase 0 is the first sample."""
        if phase:
            raw = (inputs.y - memory.y_previous) / self.sample_period
            memory.filtered = memory.filtered + self.alpha * (raw - memory.filtered)
        return [memory.filtered] + [0.0] * (self.order - 2)
