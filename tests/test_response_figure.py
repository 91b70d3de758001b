"""``response.png``: its fixed layout keeps every text inside the figure, and ``run``'s
figure process draws the library's figure, bit for bit, or leaves it to this process.

The figure process is forked from this test process, as ``run`` forks it from its own;
a test that needs it is skipped when this process has other threads (a fork copies only
the calling thread, and :func:`~gpi_cosim.cli.drawing.figure_drawer` then draws here).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
from matplotlib.text import Text
from paper import paper_data, paper_scenario, write_scenario

from gpi_cosim import load_scenario, simulate
from gpi_cosim.cli import drawing
from gpi_cosim.cli.drawing import FigureProcess, can_fork, figure_drawer
from gpi_cosim.sim.result import (
    FIGURE_DPI,
    FIGURE_SIZE,
    SimulationResult,
    drawn_by_the_package,
)

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
#: The shipped runs whose figures differ: the generic panels, a model's own middle panel,
#: a nominal input, a system of two FMUs.
SHIPPED = ["paper_single_link", "paper_inertia_wheel", "dc_motor_link", "flexible_joint",
           "motor_arm"]


def shipped(name: str, stop_time: float = 1.3):
    scenario = load_scenario(SCENARIOS / f"{name}.toml")
    return load_scenario(dict(scenario.data, simulation={**scenario.data["simulation"],
                                                         "stop_time": stop_time}),
                         name=scenario.name, folder=scenario.folder)


def diverged():
    """The paper's single link at h = 0.1 s: it diverges, and its title has two lines."""
    return paper_scenario("single_link", controller__sample_period=0.1)


def drawn_texts(figure) -> list[Text]:
    """The texts Agg drew at :data:`FIGURE_DPI`: visible, not empty, and for a tick
    label, of a tick inside the axis's view (matplotlib draws no other)."""
    figure.set_dpi(FIGURE_DPI)
    figure.canvas.draw()
    texts = []
    for ax in figure.axes:
        for axis in (ax.xaxis, ax.yaxis):
            low, high = sorted(axis.get_view_interval())
            for tick in axis.get_major_ticks():
                if not low <= tick.get_loc() <= high:
                    tick.label1.set_visible(False)
    for text in figure.findobj(Text):
        if text.get_visible() and text.get_text().strip():
            texts.append(text)
    return texts


@pytest.mark.parametrize("name", [*SHIPPED, "diverged"])
def test_every_text_of_the_figure_lies_inside_it_and_the_panels_apart(name):
    result = simulate(diverged() if name == "diverged" else shipped(name))
    figure = result.plot()
    assert tuple(figure.get_size_inches()) == FIGURE_SIZE
    texts = drawn_texts(figure)
    renderer = figure.canvas.get_renderer()
    width, height = figure.bbox.width, figure.bbox.height  # [px] at FIGURE_DPI
    labels = {text.get_text() for text in texts}
    assert {ax.get_ylabel() for ax in figure.axes} <= labels and "time t [s]" in labels
    for text in texts:
        box = text.get_window_extent(renderer)
        assert box.x0 >= 0 and box.y0 >= 0 and box.x1 <= width and box.y1 <= height, \
            (text.get_text(), box.bounds)
    top, middle, bottom = (ax.get_window_extent(renderer) for ax in figure.axes)
    assert top.y0 > middle.y1 and middle.y0 > bottom.y1  # stacked, none over another
    title = figure.get_suptitle()
    title_box = figure._suptitle.get_window_extent(renderer)
    assert title_box.y0 > top.y1  # above the panels, not over them
    if name == "diverged":
        assert result.metrics["status"] == "diverged"
        assert title.splitlines()[0].endswith(f"diverged at t = "
                                              f"{result.metrics['diverged_at']:.4g} s")
        assert "max |e| = " in title.splitlines()[1]  # the errors on a line of their own


#: Set in the pytest process that :func:`forks_here` starts.
_FRESH = "GPI_COSIM_TEST_FRESH_PROCESS"


def forks_here(request) -> bool:
    """Whether this test runs here: this process may fork (it has no thread but its
    own). Otherwise (a pytest-xdist worker has its channel's thread) the test has just
    run in a fresh pytest process of one thread, and passed there: False."""
    if can_fork():
        return True
    assert not os.environ.get(_FRESH), "the fresh pytest process has other threads"
    done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-n", "0", "-p",
                           "no:cacheprovider", request.node.nodeid], cwd=ROOT,
                          env={**os.environ, _FRESH: "1"}, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0 and "1 passed" in done.stdout, (done.stdout + done.stderr)[-4000:]
    return False


@pytest.mark.parametrize("name", ["paper_single_link", "paper_inertia_wheel", "dc_motor_link",
                                  "diverged"])
def test_the_figure_process_draws_the_library_figure_bit_for_bit(request, name, tmp_path):
    if not forks_here(request):
        return
    scenario = diverged() if name == "diverged" else shipped(name)
    result = simulate(scenario)
    process = FigureProcess(scenario)
    pid = process.pid
    process.send(result)
    png = process.done()
    result.plot(tmp_path / "here.png")
    assert png == (tmp_path / "here.png").read_bytes()
    with pytest.raises(ChildProcessError):  # it ended and was reaped
        os.waitpid(pid, os.WNOHANG)


def test_run_writes_the_library_figure(tmp_path):
    """``gpi-cosim run`` in a process of its own (so with its figure process): the figure
    is the one :meth:`SimulationResult.plot` saves."""
    scenario = paper_data("single_link", simulation__stop_time=1.3)
    result = simulate(load_scenario(scenario))
    result.plot(tmp_path / "here.png")
    path = write_scenario(tmp_path, scenario)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT),
                                                       os.environ.get("PYTHONPATH", "")]))
    process = subprocess.run([sys.executable, "-m", "gpi_cosim.cli", "run", str(path),
                              "--out", str(tmp_path / "out")], env=env, cwd=ROOT,
                             capture_output=True, text=True, timeout=300)
    assert process.returncode == 0, process.stderr
    assert process.stderr == ""
    assert (tmp_path / "out" / "response.png").read_bytes() == \
        (tmp_path / "here.png").read_bytes()


class _Killed(FigureProcess):
    """A figure process killed as soon as it is forked (as the OOM killer might)."""

    def __init__(self, scenario):
        super().__init__(scenario)
        os.kill(self.pid, signal.SIGKILL)


def test_a_figure_process_that_died_leaves_the_figure_to_this_process(request, tmp_path,
                                                                      monkeypatch):
    if not forks_here(request):
        return
    scenario = shipped("paper_single_link")
    result = simulate(scenario)
    monkeypatch.setattr(drawing, "FigureProcess", _Killed)
    with figure_drawer(scenario) as draw:
        draw(result, tmp_path / "response.png")()
    result.plot(tmp_path / "here.png")
    assert (tmp_path / "response.png").read_bytes() == (tmp_path / "here.png").read_bytes()


def recorded(base: type, forked: list) -> type:
    """``base``, each of its processes' pid noted in ``forked``."""

    class Recorded(base):
        def __init__(self, scenario):
            super().__init__(scenario)
            forked.append(self.pid)

    return Recorded


class _Stopped(FigureProcess):
    """A figure process that hangs (stopped) before it reads anything."""

    def __init__(self, scenario):
        super().__init__(scenario)
        os.kill(self.pid, signal.SIGSTOP)


def test_a_hung_figure_process_is_killed_and_the_figure_drawn_here(request, tmp_path, monkeypatch):
    """The run (more than a pipe holds) is never read: sending it times out, as waiting
    for an answer would, and the process is killed."""
    if not forks_here(request):
        return
    scenario = shipped("paper_single_link")
    result = simulate(scenario)
    assert result.trace.to_numpy().nbytes > 65536  # more than a Linux pipe's buffer
    forked = []
    monkeypatch.setattr(drawing, "FigureProcess", recorded(_Stopped, forked))
    monkeypatch.setattr(drawing, "ANSWER_TIMEOUT", 0.5)
    with figure_drawer(scenario) as draw:
        draw(result, tmp_path / "response.png")()
    result.plot(tmp_path / "here.png")
    assert (tmp_path / "response.png").read_bytes() == (tmp_path / "here.png").read_bytes()
    with pytest.raises(ProcessLookupError):
        os.kill(forked[0], 0)


def test_a_failed_fork_leaves_the_figure_to_this_process(request, tmp_path, monkeypatch):
    if not forks_here(request):
        return
    scenario = shipped("paper_single_link")
    result = simulate(scenario)
    result.plot(tmp_path / "here.png")  # first: matplotlib keeps its font files open
    open_before = len(os.listdir("/proc/self/fd"))

    def no_process():
        raise BlockingIOError(11, "Resource temporarily unavailable")

    monkeypatch.setattr(drawing.os, "fork", no_process)
    with figure_drawer(scenario) as draw:
        draw(result, tmp_path / "response.png")()
    assert len(os.listdir("/proc/self/fd")) == open_before  # its pipes closed
    assert (tmp_path / "response.png").read_bytes() == (tmp_path / "here.png").read_bytes()


@pytest.mark.parametrize("fork", [True, False])
def test_an_error_in_the_figure_is_raised_here_as_without_the_figure_process(
        request, fork, tmp_path, monkeypatch):
    """A trace without its ``control`` column: the figure process cannot draw it, and the
    error is the one ``plot`` raises in this process, with no file left."""
    if fork:
        if not forks_here(request):
            return
    else:  # as on a system without fork
        monkeypatch.setattr(drawing, "can_fork", lambda: False)
    scenario = shipped("paper_single_link")
    good = simulate(scenario)
    columns = {k: v for k, v in good.columns.items() if k != "control"}
    bad = SimulationResult(columns, good.metrics, scenario, good.verdict)
    with pytest.raises(KeyError, match="control") as direct:
        bad.plot()
    with figure_drawer(scenario) as draw:
        finish = draw(bad, tmp_path / "response.png")
        with pytest.raises(type(direct.value), match="control"):
            finish()
    assert not (tmp_path / "response.png").exists()


def test_the_figure_process_ends_with_the_block_however_it_ends(request, monkeypatch):
    if not forks_here(request):
        return
    forked = []
    monkeypatch.setattr(drawing, "FigureProcess", recorded(FigureProcess, forked))
    with pytest.raises(RuntimeError), figure_drawer(shipped("paper_single_link")):
        raise RuntimeError("the loop failed")  # before any run was sent
    with pytest.raises(ProcessLookupError):
        os.kill(forked[0], 0)  # killed and reaped: no process, not even a zombie
    with figure_drawer(None, enabled=False) as draw:
        assert draw is None  # --no-plot: nothing forked
    assert len(forked) == 1


def test_no_figure_process_without_fork_or_with_threads(monkeypatch):
    """Where a fork is not safe, the figure is drawn in this process."""
    monkeypatch.setattr(sys, "platform", "darwin")
    assert not can_fork()
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.setattr(drawing.threading, "active_count", lambda: 2)
    assert not can_fork()
    monkeypatch.setattr(drawing.threading, "active_count", lambda: 1)
    assert can_fork()


class _OwnFigure:
    """A plug-in model with a figure hook of its own, which may read the trace as a
    DataFrame."""

    def response_style(self, trace):
        return None


def test_a_model_with_its_own_figure_hook_is_drawn_in_this_process(monkeypatch):
    assert drawn_by_the_package(shipped("paper_inertia_wheel"))  # a built-in hook
    assert drawn_by_the_package(shipped("paper_single_link"))  # no hook
    plugin = SimpleNamespace(controller=SimpleNamespace(model=_OwnFigure()))
    assert not drawn_by_the_package(plugin)
    forked = []
    monkeypatch.setattr(drawing, "can_fork", lambda: True)
    monkeypatch.setattr(drawing, "FigureProcess", forked.append)
    with figure_drawer(plugin) as draw:
        assert draw is not None and forked == []

