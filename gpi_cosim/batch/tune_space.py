"""A tune's search space and perturbation set, read from the flags and checked up front.

:class:`Parameter` is one design value searched (``--param KEY=LOW:HIGH``,
:func:`parse_param`); :func:`parse_over` reads one axis of the set
(``--over KEY=LOW:HIGH:N``) from its count, before a single value is made, so that an N
of 10¹¹ is refused at once. :func:`check_counts` bounds the flags' integers (seed,
budget, the set's size) and :func:`check_keys` loads the scenario at each key's LOW and
HIGH: a key the scenario does not have, one that takes no number, one that changes
nothing (another kind's option: fixed) or whose range the scenario refuses is one line
naming the flag, before the tune's folder exists.

Imports: errors, config (load, overrides), batch (plan, child_calls, run).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gpi_cosim.config.overrides import with_overrides
from gpi_cosim.config.schema import MAX_SEED
from gpi_cosim.errors import GpiCosimError

__all__ = ["MAX_EVALUATIONS", "MAX_SEED", "MAX_SET_RUNS", "Parameter", "check_counts",
           "check_keys", "parse_over", "parse_param"]

#: Significant digits of every design value tried.
DIGITS = 6
#: The most designs one tune may try.
MAX_EVALUATIONS = 1_000_000
#: The most runs of the perturbation set (the product of the --over counts): every
#: design runs all of them.
MAX_SET_RUNS = 100_000


@dataclass(frozen=True)
class Parameter:
    """One design value searched: a dotted scenario key within [low, high].

    Attributes
    ----------
    key : str
        E.g. ``controller.design.wn``.
    low, high : float
        The bounds, in the key's unit (``wn`` in rad per time unit of ``design.time``).
    """

    key: str
    low: float
    high: float

    @property
    def log(self) -> bool:
        """Searched in log space (the low bound is > 0)."""
        return self.low > 0

    def clip(self, value: float) -> float:
        """``value`` within the bounds, rounded to :data:`DIGITS` digits."""
        return float(f"{min(max(value, self.low), self.high):.{DIGITS}g}")

    def to_search(self, value: float) -> float:
        return math.log(self.clip(value)) if self.log else self.clip(value)

    def from_search(self, x: float) -> float:
        return self.clip(math.exp(x) if self.log else x)

    @property
    def bounds(self) -> tuple[float, float]:
        return (self.to_search(self.low), self.to_search(self.high))


def parse_param(text: str) -> Parameter:
    """``KEY=LOW:HIGH`` as a :class:`Parameter`.

    Raises
    ------
    GpiCosimError
        For a malformed text or bounds that are not finite with low < high.
    """
    key, sep, rest = text.partition("=")
    parts = rest.split(":")
    try:
        low, high = (float(v) for v in parts) if sep and len(parts) == 2 else (None, None)
    except ValueError:
        low = high = None
    if not key.strip() or low is None or not (math.isfinite(low) and math.isfinite(high)
                                              and low < high):
        raise GpiCosimError(f"--param {text!r}: write KEY=LOW:HIGH with finite LOW < HIGH, "
                            "e.g. controller.design.wn=0.5:8")
    return Parameter(key.strip(), low, high)


def parse_over(text: str) -> tuple[str, list]:
    """``KEY=LOW:HIGH:N`` as the key and its N values, evenly spaced from LOW to HIGH.

    N is checked before any value is made.

    Raises
    ------
    GpiCosimError
        For a malformed text, bounds that are not finite with LOW < HIGH, or N not an
        integer in [2, :data:`MAX_SET_RUNS`].

    Examples
    --------
    >>> parse_over("events[0].factor=0.5:1.5:3")
    ('events[0].factor', [0.5, 1.0, 1.5])
    """
    key, sep, rest = text.partition("=")
    parts = rest.split(":")
    try:
        low, high, n = float(parts[0]), float(parts[1]), int(parts[2])
        ok = sep and key.strip() and len(parts) == 3 and math.isfinite(low) and \
            math.isfinite(high) and low < high
    except (ValueError, IndexError):
        ok = False
    if not ok:
        raise GpiCosimError(f"--over {text!r}: write KEY=LOW:HIGH:N with finite LOW < HIGH "
                            "and N >= 2 points, e.g. events[0].factor=0.5:2.0:4")
    if not 2 <= n <= MAX_SET_RUNS:
        raise GpiCosimError(f"--over {text!r}: N must be an integer from 2 to {MAX_SET_RUNS} "
                            f"(every design runs the whole set), got {n}")
    step = (high - low) / (n - 1)
    return key.strip(), [float(f"{low + i * step:.12g}") for i in range(n)]


def _check_integer(value, flag: str, low: int, high: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise GpiCosimError(f"{flag} {value!r}: must be an integer from {low} to {high}")


def check_counts(seed, max_evaluations, parameters, over) -> None:
    """The flags' integers and keys that need no scenario: the seed, the budget, each key
    once, and the set's size (the product of the --over counts).

    Raises
    ------
    GpiCosimError
        One line naming the flag and the accepted range.
    """
    _check_integer(seed, "--seed", 0, MAX_SEED)
    _check_integer(max_evaluations, "--max-evaluations", 1, MAX_EVALUATIONS)
    for flag, keys in (("--param", [p.key for p in parameters or ()]),
                       ("--over", [key for key, _ in over])):
        twice = sorted({key for key in keys if keys.count(key) > 1})
        if twice:
            raise GpiCosimError(f"{flag} {twice[0]}: given twice; give each key once")
    runs = math.prod(len(values) for _, values in over)
    if runs > MAX_SET_RUNS:
        counts = " × ".join(str(len(values)) for _, values in over)
        raise GpiCosimError(f"--over: the set has {counts} = {runs} runs per design, more "
                            f"than {MAX_SET_RUNS}; use fewer points")


def _validated(data: dict, scenario, pairs: dict, label: str):
    """The scenario's validated parts with ``pairs`` set (what a run depends on)."""
    from gpi_cosim.config.load import load_scenario

    loaded = load_scenario(with_overrides(data, pairs.items(), label), name=scenario.name,
                           folder=scenario.folder, label=label)
    return loaded, (loaded.plant, loaded.reference, loaded.controller, loaded.simulation,
                    loaded.perturbations)


def _check_key(data: dict, scenario, flag: str, key: str, ends: tuple, start: dict) -> None:
    """``key`` at both ends of its range loads and changes the runs."""
    parts = []
    for value in ends:
        try:
            parts.append(_validated(data, scenario, start | {key: value},
                                    f"{scenario.source} ({flag} {key} = {value:g})")[1])
        except GpiCosimError as error:
            if flag == "--param" and _takes_integers(data, scenario, key, value, start):
                raise GpiCosimError(f"--param {key}: an integer key, which the search (over "
                                    "real numbers) cannot tune; give its values to --over "
                                    f"{key}=LOW:HIGH:N or a [sweep] instead") from None
            raise GpiCosimError(f"{flag} {key}: the scenario refuses {value:g} ({error}); "
                                "name a numeric key of the scenario within the range it "
                                "accepts") from None
    if parts[0] == parts[1]:
        raise GpiCosimError(f"{flag} {key}: from {ends[0]:g} to {ends[1]:g} it changes "
                            f"nothing in the runs of {scenario.source} (a key the scenario "
                            "does not use, or another controller kind's); name a key that "
                            "the runs depend on")


def _takes_integers(data: dict, scenario, key: str, value: float, start: dict) -> bool:
    """Whether ``key`` refuses the real ``value`` but takes it as an integer."""
    if not float(value).is_integer():
        return False
    try:
        _validated(data, scenario, start | {key: int(value)}, str(scenario.source))
    except GpiCosimError:
        return False
    return True


def check_keys(data: dict, scenario, parameters, start: dict, over, plants=None) -> None:
    """Every tuned and every --over key, loaded at the ends of its range, then the
    scenario's design checked against its FMU(s) as a sweep checks its runs.

    Parameters
    ----------
    data : dict
        The scenario's data, the set as its ``[sweep]``.
    scenario : Scenario
        That data, loaded.
    parameters : tuple of Parameter
    start : dict
        The scenario's own design, by key (the other parameters' values while one is
        checked).
    over : tuple of (str, list)
    plants : PlantCache, optional
        Where to open the FMU(s) for the check, kept open for the tune's runs (unless
        the runs are code not ours, checked in a process of their own).

    Raises
    ------
    GpiCosimError
        One line naming the flag, the key and the fix; nothing is written.
    """
    from gpi_cosim.batch.child_calls import checked_plan, plan_runs_user_code
    from gpi_cosim.batch.plan import plan_sweep
    from gpi_cosim.batch.run import check_plan

    for p in parameters:
        _check_key(data, scenario, "--param", p.key, (p.low, p.high), start)
    for key, values in over:
        _check_key(data, scenario, "--over", key, (values[0], values[-1]), start)
    design, _ = _validated(data, scenario, start, scenario.source)
    plan = plan_sweep(design, validate=False, progress=False)
    if plants is None or plan_runs_user_code(plan):
        checked_plan(plan)
    else:
        check_plan(plan, plants)
