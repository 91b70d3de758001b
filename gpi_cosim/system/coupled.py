"""The Model Exchange components of a system, integrated as one ODE by one solver.

A system's ME components are strongly coupled: their states form one vector, and at
every evaluation of its derivative the connections between them are applied first, in
the order of their direct feedthrough. So a split model integrates as its monolithic
twin would. For the rest of the system the group is one CS element: its inputs from
other components are held over the communication step, and :meth:`CoupledModelExchange.step`
advances it from t by h with CVODE (fmpy's wrapper), restarted at every step because the
held inputs jump.

The components must have no event indicators: a state event of one FMU inside the
joint integration is refused with one line.

Imports: errors, fmi.adapters (the failure status).
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable, Sequence

from gpi_cosim.errors import FmuError, ScenarioError
from gpi_cosim.fmi.adapters import FMI_FAILURE

_DOUBLE = ctypes.sizeof(ctypes.c_double)


def _shifted(pointer, offset: int):
    """``pointer + offset`` doubles, as a ``POINTER(c_double)``."""
    address = ctypes.cast(pointer, ctypes.c_void_p).value + offset * _DOUBLE
    return ctypes.cast(address, ctypes.POINTER(ctypes.c_double))


class CoupledModelExchange:
    """ME components as one ODE.

    Parameters
    ----------
    plants : dict of str to Plant
        The ME components by path, opened with ``interface = "me"`` and started.
    feeds : sequence of (str, callable)
        ``(path, feed)`` for the connections among them, in feedthrough order: ``feed()``
        sets that component's inputs from its ME sources' outputs and returns a status.
        None of them may drive an input the loop drives; the master replaces
        :attr:`feeds` when the loop's inputs become known.
    tolerance : float
        CVODE's relative tolerance (absolute: times each state's nominal).
    start_time : float
        [s].
    source : str
        The system's file, for messages.
    """

    def __init__(self, plants: dict, feeds: Sequence[tuple[str, Callable[[], int]]],
                 tolerance: float, start_time: float, source: str):
        from fmpy.sundials import CVodeSolver

        self.plants, self.feeds, self.source = plants, list(feeds), source
        self.sizes = []
        for path, plant in plants.items():
            md = plant.description
            if md.numberOfEventIndicators:
                raise ScenarioError(f"{source}: component {path!r} has event indicators, "
                                    "which the coupled Model Exchange integration does not "
                                    "handle; set its implementation (or plant.interface) to "
                                    "\"cs\"")
            self.sizes.append((plant.adapter.fmu, md.numberOfContinuousStates,
                               getattr(plant.adapter.fmu, plant.adapter.derivatives_method)))
        nx = sum(n for _, n, _ in self.sizes)

        class _NoInput:
            def apply(self, t):
                pass

        self.solver = CVodeSolver(
            nx=nx, nz=0, get_x=self._get_x, set_x=self._set_x, get_dx=self._get_dx,
            get_z=lambda z, nz: None, get_nominals=self._get_nominals,
            set_time=self._set_time, input=_NoInput(), startTime=start_time,
            relativeTolerance=tolerance, maxNumSteps=100000)

    def _each(self, pointer, method: str | None):
        offset = 0
        for fmu, n, derivatives in self.sizes:
            if n:
                call = derivatives if method is None else getattr(fmu, method)
                call(_shifted(pointer, offset), n)
            offset += n

    def _get_x(self, x, nx):
        self._each(x, "getContinuousStates")

    def _get_nominals(self, x, nx):
        self._each(x, "getNominalsOfContinuousStates")

    def _set_x(self, x, nx):
        self._each(x, "setContinuousStates")
        for path, feed in self.feeds:
            if feed() >= FMI_FAILURE:
                raise FmuError(f"{self.source}: component {path!r}: setting its connected "
                               f"inputs failed inside the coupled integration{self._logged()}")

    def _logged(self) -> str:
        """What the components logged last (``" (arm: [error] ...)"``), for a failure
        whose FMI call alone does not say which component failed or why."""
        said = [f"{path}: {plant.log.last()}" for path, plant in self.plants.items()
                if plant.log.messages]
        return f" ({'; '.join(said)})" if said else ""

    def _get_dx(self, dx, nx):
        self._each(dx, None)

    def _set_time(self, t):
        for fmu, _, _ in self.sizes:
            fmu.setTime(t)

    # --- the joint right-hand side, for linearization -------------------------------------
    @property
    def size(self) -> int:
        """The number of joint states."""
        return sum(n for _, n, _ in self.sizes)

    def states(self) -> list[float]:
        """The joint state vector (the components' states in order, their own units)."""
        buffer = (ctypes.c_double * max(self.size, 1))()
        self._get_x(buffer, self.size)
        return list(buffer[:self.size])

    def set_states(self, values) -> None:
        """Set the joint states, then the connections among the components."""
        self._set_x((ctypes.c_double * max(self.size, 1))(*values), self.size)

    def derivatives(self) -> list[float]:
        """The joint state derivatives at the current states and inputs.

        Raises
        ------
        FmuError
            If a component's derivatives fail (an FMI error status).
        """
        buffer = (ctypes.c_double * max(self.size, 1))()
        try:
            self._get_dx(buffer, self.size)
        except FmuError:
            raise
        except Exception as error:  # fmpy's FMICallException of a component
            raise FmuError(f"{self.source}: the coupled Model Exchange components' "
                           f"derivatives failed: {error}") from None
        return list(buffer[:self.size])

    def step(self, t: float, h: float) -> int:
        """Advance the group from t [s] to t + h [s]; 0, or raises FmuError."""
        self.solver.reset(t)
        end = t + h
        try:
            _, _, reached = self.solver.step(t, end)
        except RuntimeError as error:
            raise FmuError(f"{self.source}: CVODE failed on the coupled Model Exchange "
                           f"components at t = {t:.6g} s: {error}") from None
        self._set_time(reached)
        for path, plant in self.plants.items():
            _, terminate = plant.adapter.fmu.completedIntegratorStep()
            if terminate:
                raise FmuError(f"{self.source}: component {path!r} requested termination at "
                               f"t = {reached:.6g} s")
        return 0
