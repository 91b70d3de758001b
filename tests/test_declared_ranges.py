"""Values outside the range an FMU declares for a parameter (its ``min`` and ``max``) are
refused before a run, as FMI forbids setting them: a ``plant.parameters`` value, and the
new value of a parameter jump (``events[i].value``, or ``factor`` × its start value),
each in one line naming its key, the range and its unit. Inside the range the run is the
one without the declaration, bit for bit."""

from __future__ import annotations

import math
import re
import warnings
import zipfile

import pytest
from paper import paper_data
from third_party_fmus import rewrite_zip

from gpi_cosim import load_scenario, simulate
from gpi_cosim.errors import FmuError
from gpi_cosim.fmi.build import fmu_path

LOW, HIGH = 0.1, 2.0  # [kg], the link mass's declared range


@pytest.fixture(scope="module", params=[2, 3])
def bounded(request, tmp_path_factory):
    """``(path, FMI version)`` of the single link (FMI 2 or 3) whose mass declares
    min = 0.1 kg and max = 2 kg, as a Dymola export declares a mass's."""
    source = fmu_path("SingleLinkManipulator", request.param)
    with zipfile.ZipFile(source) as archive:
        xml = archive.read("modelDescription.xml").decode()
    if request.param == 2:
        pattern = r'(<ScalarVariable name="m"[^>]*>\s*<Real [^>]*?)min="0.0" '
    else:
        pattern = r'(<Float64 name="m" [^>]*?)min="0.0" '
    xml, count = re.subn(pattern, rf'\1min="{LOW}" max="{HIGH}" ', xml)  # ours: [0, inf)
    assert count == 1
    folder = tmp_path_factory.mktemp(f"bounded{request.param}")
    return rewrite_zip(source, folder / "link.fmu",
                       replace={"modelDescription.xml": xml.encode()}), request.param


def scenario(fmu, **changes):
    data = paper_data("single_link", simulation__stop_time=1.0)
    data["plant"] = {"fmu": str(fmu), "input": "T", "output": "theta", "velocity": "omega",
                     "parameters": changes.pop("parameters", {})}
    data["controller"]["model"] = {"kind": "single_link"}
    data.update(changes)
    return load_scenario(data)


@pytest.mark.parametrize(("changes", "key", "value"), [
    ({"parameters": {"m": -0.5}}, "plant.parameters.m", "-0.5 kg"),
    ({"parameters": {"m": 2.5}}, "plant.parameters.m", "2.5 kg"),
    ({"events": [{"time": 0.5, "parameter": "m", "factor": -1.0}]}, "events[0].factor",
     "-0.5 kg"),
    ({"events": [{"time": 0.5, "parameter": "m", "factor": 0.0}]}, "events[0].factor",
     "0 kg"),
    ({"parameters": {"m": 1.5}, "events": [{"time": 0.5, "parameter": "m", "factor": 2.0}]},
     "events[0].factor", "3 kg"),  # of the start value plant.parameters gives
    ({"events": [{"time": 0.5, "parameter": "m", "value": 0.05}]}, "events[0].value",
     "0.05 kg"),
])
def test_a_value_outside_the_declared_range_is_refused_naming_its_key(bounded, changes, key,
                                                                    value):
    with pytest.raises(FmuError) as raised:
        simulate(scenario(bounded[0], **changes))
    error = raised.value
    assert error.key == key, str(error)
    assert f"{value} is outside [{LOW:g}, {HIGH:g}] kg, the range its FMU declares for 'm'" \
        in str(error)
    assert error.fix and "inside" in error.fix


def test_inside_the_range_the_run_is_the_undeclared_ones(bounded):
    jump = {"events": [{"time": 0.5, "parameter": "m", "factor": 3.0}]}  # 0.5 → 1.5 kg
    declared = simulate(scenario(bounded[0], **jump))
    plain = simulate(scenario(fmu_path("SingleLinkManipulator", bounded[1]), **jump))
    assert declared.metrics == plain.metrics


def test_errors_name_the_event_as_the_file_numbers_it_and_refuse_a_clash(bounded):
    """Events are applied in time order, but an error names the one of the file: the
    second, earlier one here. Two jumps of one parameter at one time would lose one."""
    later, earlier = ({"time": 0.8, "parameter": "m", "factor": 1.5},
                      {"time": 0.3, "parameter": "m", "factor": -2.0})
    with pytest.raises(FmuError) as raised:
        simulate(scenario(bounded[0], events=[later, earlier]))
    assert raised.value.key == "events[1].factor"
    from gpi_cosim.errors import ScenarioError

    with pytest.raises(ScenarioError, match=r"events\[1\].time: events\[0\] sets m at the "
                                            r"same time \(0.8 s\)"):
        scenario(bounded[0], events=[later, {**later, "factor": 0.5}])


def test_a_factor_of_a_parameter_that_starts_at_zero_is_warned_of(bounded):
    """The link's friction c starts at 0: a factor changes nothing, and one line says so
    and names value; a value jump is not warned of."""
    with pytest.warns(UserWarning, match=r"events\[0\].factor: c is 0 at the start, so "
                                         r"1.5 × 0 changes nothing; give events\[0\].value"):
        simulate(scenario(bounded[0], events=[{"time": 0.5, "parameter": "c", "factor": 1.5}]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        simulate(scenario(bounded[0], events=[{"time": 0.5, "parameter": "c", "value": 0.01}]))


def test_two_jumps_on_one_communication_point_are_refused(bounded):
    """0.9996 s and 1.0 s both land on the sample at 1.0 s (h = 1 ms): the second would
    overwrite the first."""
    from gpi_cosim.errors import ScenarioError

    events = [{"time": 0.9996, "parameter": "m", "factor": 1.5},
              {"time": 1.0, "parameter": "m", "factor": 0.8}]
    with pytest.raises(ScenarioError, match=r"events\[1\].time: lands on the communication "
                                            r"point of events\[0\] \(t = 1 s\)"):
        simulate(scenario(bounded[0], events=events))


@pytest.mark.parametrize("version", [2, 3])
def test_our_plants_declare_their_physical_parameters_nonnegative(version):
    """Masses, lengths, inertias, g, friction, resistance, inductance, the motor and
    spring constants are ≥ 0 in every built-in plant's description (model.toml's min),
    so that a jump to a negative mass is refused on our plants too; angles are not."""
    from gpi_cosim.fmi.build import fmu_path, plant_names
    from gpi_cosim.fmi.description import read_description
    from gpi_cosim.fmi.roles import declared_range

    physical = {"kg", "m", "kg.m2", "N.m.s/rad", "Ohm", "H", "N.m/A", "N.m/rad", "m/s2"}
    for name in plant_names():
        for variable in read_description(fmu_path(name, version)).modelVariables:
            if variable.causality != "parameter":
                continue
            low, high = declared_range(variable)
            assert (low, high) == ((0.0 if variable.unit in physical else -math.inf),
                                   math.inf), (name, variable.name, variable.unit)
    data = paper_data("single_link", simulation__stop_time=1.0)
    data["plant"]["fmi_version"] = version
    data["events"] = [{"time": 0.5, "parameter": "m", "factor": -1.0}]
    with pytest.raises(FmuError, match=r"events\[0\].factor: -0.5 kg is outside \[0, inf\] "):
        simulate(load_scenario(data))


@pytest.mark.parametrize(("bounds", "says"), [
    ({"min": 1.0}, r"start.*0.5 is outside \[min, max\] = \[1.0, None\]"),
    ({"min": 2.0, "max": 1.0}, r"min.*2.0 is above max 1.0"),
    ({"max": "big"}, r"max.*must be a number"),
])
def test_a_bad_declared_range_in_model_toml_is_one_build_error(tmp_path, bounds, says):
    import shutil

    from gpi_cosim.errors import BuildError
    from gpi_cosim.fmi.build import load_plant, source_root

    folder = tmp_path / "SingleLinkManipulator"
    shutil.copytree(source_root() / "SingleLinkManipulator", folder)
    toml = (folder / "model.toml").read_text()
    extra = "".join(f"{k} = {v!r}\n".replace("'", '"') for k, v in bounds.items())
    toml = toml.replace('unit = "kg"\nmin = 0.0\n', 'unit = "kg"\n' + extra, 1)
    (folder / "model.toml").write_text(toml)
    with pytest.raises(BuildError, match=says):
        load_plant(folder)
