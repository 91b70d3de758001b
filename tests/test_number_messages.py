"""A value that is not a number names the quantity its key takes, with its unit.

Only angle keys (``reference.initial``/``final``) and FMU parameters (whose unit the
scenario cannot know) read multiples of pi; every other key says "must be a number",
with its unit when the schema or the model's docstring gives one.
"""

from __future__ import annotations

import math
import re

import pytest
from paper import paper_data

from gpi_cosim import load_scenario
from gpi_cosim.errors import ScenarioError

CASES = {  # dotted key -> (value, what the message must say)
    "controller.model.m": ("heavy", r"must be a number \[kg\], got 'heavy'"),
    "controller.model.l": ("pi", r"must be a number \[m\], got 'pi'"),
    "controller.design.wn": ("fast", r"must be a number \[rad per time unit\]"),
    "controller.design.chi": ("x", r"must be a number, got 'x'"),
    "controller.sample_period": ("pi", r"must be a number \[s\], got 'pi'"),
    "controller.torque_limit": (["low", 1.0], r"must be a number \[N·m\]"),
    "simulation.stop_time": ("x", r"must be a number \[s\]"),
    "plant.parameters.m": ("heavy", r"cannot read 'heavy' as a number in the FMU's unit"),
    "disturbance.amplitude": ("x", r"must be a number \[N·m\]"),
    "sensor.noise_std": ("x", r"must be a number \[rad\]"),
}


@pytest.mark.parametrize("key", list(CASES))
def test_a_value_that_is_not_a_number_names_the_right_quantity(key):
    value, message = CASES[key]
    data = paper_data("single_link", **{key.replace(".", "__"): value})
    if key.startswith("disturbance"):
        data["disturbance"].setdefault("kind", "step")
    with pytest.raises(ScenarioError, match=re.escape(key) + r"(\.0)?: " + message) as raised:
        load_scenario(data)
    assert "angle" not in str(raised.value) or key.startswith("plant.parameters")


def test_an_event_time_and_value_say_a_number():
    data = paper_data("single_link")
    data["events"] = [{"time": "soon", "parameter": "m", "factor": 2.0}]
    with pytest.raises(ScenarioError, match=r"events\[0\]\.time: must be a number \[s\]"):
        load_scenario(data)
    data["events"] = [{"time": 1.0, "parameter": "m", "value": "heavy"}]
    with pytest.raises(ScenarioError, match=r"events\[0\]\.value: must be a number, got"):
        load_scenario(data)


def test_angle_keys_and_fmu_parameters_read_multiples_of_pi():
    scenario = load_scenario(paper_data("single_link", reference__initial="-pi/2",
                                        plant__parameters__theta0="-pi/2"))
    assert scenario.reference.initial == -math.pi / 2
    assert scenario.plant.parameters["theta0"] == -math.pi / 2
    with pytest.raises(ScenarioError, match=r"reference\.final: cannot read 'up' as an angle"):
        load_scenario(paper_data("single_link", reference__final="up"))


# Extreme values: every numeric key of the schema, refused at its key, never a traceback.

from gpi_cosim import simulate  # noqa: E402
from gpi_cosim.cli import main  # noqa: E402
from gpi_cosim.config.overrides import set_dotted  # noqa: E402
from gpi_cosim.config.schema import KEY_UNITS, key_limit  # noqa: E402
from gpi_cosim.errors import GpiCosimError  # noqa: E402
from gpi_cosim.models import MODELS  # noqa: E402
from gpi_cosim.models.plant_facts import plant_parameters  # noqa: E402

#: Keys read as TOML integers (the others take floats): sizes in bytes, and these.
INTEGER_KEYS = ("simulation.substeps", "controller.integrals", "controller.delay",
                "sensor.counts_per_revolution", "sensor.seed",
                *(key for key, unit in KEY_UNITS.items() if unit == "bytes"))
#: Keys read only for a system of FMUs (``plant.system``).
SYSTEM_KEYS = ("plant.max_document_size",)
SCENARIOS = __import__("pathlib").Path(__file__).resolve().parents[1] / "scenarios"
#: Keys that hold a list of numbers, not a number.
LIST_KEYS = ("controller.observer_poles",)
#: Controller kinds that read a key of their own (the first kind that declares it).
KIND_OF_OPTION = {f"controller.{key}": name for name, cls in
                  __import__("gpi_cosim.control", fromlist=["CONTROLLERS"]).CONTROLLERS.items()
                  for key in cls.scenario_options}


def numeric_keys() -> list[str]:
    """Every numeric key: the schema's (units), the nominal model's parameters (its
    dataclass fields), the plant's parameters and the numeric keys without a unit."""
    keys = [key.replace("[]", "[0]") for key in KEY_UNITS if key not in LIST_KEYS]
    model = MODELS["single_link"]  # the paper scenario's: the plant's own
    keys += [f"controller.model.{name}" for name in model.__dataclass_fields__]
    keys += [f"plant.parameters.{name}" for name in plant_parameters("SingleLinkManipulator")]
    return keys + ["events[0].value", "sensor.seed"]


def context(key: str) -> dict:
    """The paper scenario (0.05 s long) with what ``key`` needs beside it: its table, its
    controller kind, no conflicting design keys."""
    data = paper_data("single_link", simulation__stop_time=0.05)
    if key in SYSTEM_KEYS:  # the SSD scenario, its file named absolutely
        from paper import tomllib

        data = tomllib.loads((SCENARIOS / "motor_arm_ssp.toml").read_text())
        data["plant"]["system"] = str(SCENARIOS / data["plant"]["system"])
        data["simulation"]["stop_time"] = 0.05
    if key.startswith("disturbance."):
        data["disturbance"] = {"kind": "sine", "amplitude": 0.1, "frequency": 1.0}
    if key.startswith("sensor."):
        data["sensor"] = {"noise_std": 1e-3}
    if key.startswith("events["):
        data["events"] = [{"time": 0.01, "parameter": "m"} |
                          ({"value": 0.6} if key.endswith("value") else {"factor": 1.1})]
    if key in KIND_OF_OPTION:
        data["controller"]["kind"] = KIND_OF_OPTION[key]
    if key == "controller.design.bandwidth":
        data["controller"]["design"] = {"bandwidth": 10.0}
    return data


def with_key(key: str, value) -> dict:
    """:func:`context` with ``key`` set to ``value``."""
    data = context(key)
    set_dotted(data, key, value)
    return data


EXTREMES = (1e308, -1e308, math.inf, -math.inf, math.nan, 2 ** 70, -2 ** 70, 2 ** 1100)


@pytest.mark.parametrize("key", numeric_keys())
def test_an_extreme_value_is_refused_at_its_key_with_the_range(key):
    """1e308, inf, nan, and integers too large for any unit are refused by the loader,
    in one line naming the key (no OverflowError later, in the trajectory or the FMU)."""
    for value in EXTREMES:
        value = int(value) if key in INTEGER_KEYS and isinstance(value, float) and \
            math.isfinite(value) else value
        with pytest.raises(ScenarioError) as raised:
            load_scenario(with_key(key, value))
        message = str(raised.value)
        assert "\n" not in message and f": {key}: " in message, (value, message)


@pytest.mark.parametrize("key", numeric_keys())
def test_at_its_limit_a_key_loads_or_is_refused_and_a_short_run_never_raises(key):
    """The largest magnitude accepted (either sign) leaves the arithmetic finite: the
    loader refuses it for a reason of its own or a 0.05 s run ends with a status."""
    limit = key_limit(key)
    for value in (limit, -limit):
        value = int(value) if key in INTEGER_KEYS else value
        try:
            scenario = load_scenario(with_key(key, value))
        except ScenarioError:
            continue
        try:
            result = simulate(scenario)
        except GpiCosimError:
            continue  # e.g. the FMU refusing a parameter: one line
        assert result.metrics["status"] in ("ok", "lost", "diverged"), (key, value)


@pytest.mark.parametrize("key", numeric_keys())
def test_set_with_an_extreme_value_is_one_line_exit_2_and_writes_nothing(key, tmp_path,
                                                                         capsys):
    from paper import write_scenario

    path = write_scenario(tmp_path, context(key), "s.toml")
    for text in ("1e308", "-1e308", "inf", "nan", str(2 ** 70)):
        out = tmp_path / f"out-{text}"
        code = main(["run", str(path), "--out", str(out), "--set", f"{key}={text}"])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and key in err[0], (text, err)
        assert not out.exists()


@pytest.mark.parametrize("seed", [0, 1, 2 ** 31, 2 ** 32 - 1, 2 ** 32, 2 ** 64, -1])
def test_every_seed_takes_one_range(tmp_path, seed):
    """``sensor.seed``, ``sweep.random.seed`` and ``tune --seed`` accept the same integers,
    0 to 2³² − 1: one value is a valid seed everywhere or nowhere."""
    from gpi_cosim.batch.plan import plan_sweep
    from gpi_cosim.batch.tune_space import check_counts
    from gpi_cosim.config.schema import MAX_SEED
    from gpi_cosim.errors import GpiCosimError

    valid = 0 <= seed <= MAX_SEED
    data = paper_data("single_link")
    data["sensor"] = {"noise_std": 1e-4, "seed": seed}
    data["sweep"] = {"random": {"n": 2, "seed": seed,
                                "draws": {"controller.design.wn": {"uniform": [1.0, 2.0]}}}}
    outcomes = []
    for check in (lambda: load_scenario(data),
                  lambda: plan_sweep(load_scenario({**data, "sensor": {}})),
                  lambda: check_counts(seed, 10, [], [])):
        try:
            check()
            outcomes.append(True)
        except GpiCosimError as error:
            assert "seed" in str(error) and "\n" not in str(error)
            outcomes.append(False)
    assert outcomes == [valid] * 3
