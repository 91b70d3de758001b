"""The metrics of a run computed in C: by its loop's library, or for a loop in Python by
``trace_metrics.c`` built alone.

After the loop in C, computing the metrics (:func:`~gpi_cosim.sim.metrics.trace_metrics`)
and the verdict's window peaks (:func:`~gpi_cosim.sim.verdict.tail_peaks`) in NumPy was the
largest part of a sweep run's fixed cost: some thirty small array operations, each slow
again on caches the loop has just cooled. ``trace_metrics.c``, in every loop library,
computes the same values in one call, in NumPy's arithmetic (its pairwise sum, over the
whole array or, before NumPy 2.3, over each ``np.getbufsize()`` terms in turn, 8192 unless
``np.setbufsize`` changed it: :attr:`MetricsKernel.buffered`). Python's
functions stay the definition: :class:`MetricsKernel` is used only once it has given
their bits on probe traces in this process, and with the metric keys they have; NumPy
computes them still for a ``t`` that is not increasing (a loop's always is).

Imports: sim.metrics, sim.verdict; sim.native_library (on use).
"""

from __future__ import annotations

import ctypes
import threading
import weakref

import numpy as np

from gpi_cosim.sim.metrics import METRIC_KEYS, trace_metrics
from gpi_cosim.sim.verdict import GROWTH_WINDOW, tail_peaks

#: NumPy's default buffer [elements], which the probe sums with: before NumPy 2.3 an array
#: is summed pairwise one buffer at a time (:attr:`MetricsKernel.buffered`).
DEFAULT_BUFFER = 8192
#: The kernel of each library, once its probe has run (None where it failed).
_KERNELS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_LOCK = threading.Lock()


class MetricsKernel:
    """``trace_metrics`` of a loop library: a trace's metrics and its window peaks.

    Parameters
    ----------
    library : ctypes.CDLL
        A loop library (:func:`gpi_cosim.sim.native_library.compiled_loop`).
    """

    def __init__(self, library: ctypes.CDLL):
        self._function = library.trace_metrics
        self._function.restype = ctypes.c_int64
        self._function.argtypes = [ctypes.c_void_p] * 3 + [ctypes.c_int64, ctypes.c_double,
                                                           ctypes.c_int64, ctypes.c_void_p]
        self.keys = tuple(ctypes.c_char_p.in_dll(library, "trace_metric_keys").value
                          .decode().split())
        #: Whether NumPy sums each buffer of terms (``np.getbufsize()``) pairwise in turn,
        #: else all at once; the probe sets what this NumPy's bits show.
        self.buffered = False

    @property
    def block(self) -> int:
        """The terms the C sums pairwise at a time: NumPy's buffer now, or 0 (all)."""
        return np.getbufsize() if self.buffered else 0

    def __call__(self, t: np.ndarray, e: np.ndarray, u: np.ndarray,
                 window: float = GROWTH_WINDOW) -> tuple[dict[str, float], tuple[float, float]]:
        """The metrics of samples 0 … n − 1 (n ≥ 1) and ``tail_peaks(t, e, window)``.

        Parameters
        ----------
        t, e, u : ndarray
            Time [s], error [rad or m] and input [N·m, V or N], float64, of one length.
        window : float
            The verdict's window, as a fraction of the run.

        Returns
        -------
        (dict, (float, float))
            As :func:`~gpi_cosim.sim.metrics.trace_metrics` and
            :func:`~gpi_cosim.sim.verdict.tail_peaks` give them.

        Raises
        ------
        MemoryError
            If the C has no memory for its work array.
        """
        t, e, u = (np.ascontiguousarray(x, dtype=float) for x in (t, e, u))
        out = np.empty(len(self.keys) + 2)
        if len(t) == 0 or not len(t) == len(e) == len(u):  # NumPy raises, as it would
            return trace_metrics(t, e, u), tail_peaks(t, e, window)
        code = self._function(t.ctypes.data, e.ctypes.data, u.ctypes.data, len(t), window,
                              self.block, out.ctypes.data)
        if code < 0:
            raise MemoryError(f"trace_metrics in C: no memory for {len(t)} samples")
        if code > 0:  # t decreases or is NaN somewhere: searchsorted is NumPy's own then
            return trace_metrics(t, e, u), tail_peaks(t, e, window)
        values = out.tolist()
        return dict(zip(self.keys, values, strict=False)), (values[-2], values[-1])


def metrics_kernel(library: ctypes.CDLL) -> MetricsKernel | None:
    """The library's :class:`MetricsKernel`, or None if it does not give the metric keys
    and the bits of :func:`~gpi_cosim.sim.metrics.trace_metrics` and
    :func:`~gpi_cosim.sim.verdict.tail_peaks` (this NumPy sums otherwise, or a metric was
    added in Python only): then NumPy computes them. Probed once per library."""
    try:
        return _KERNELS[library]
    except KeyError:
        with _LOCK:
            if library not in _KERNELS:
                try:
                    kernel = _probed(MetricsKernel(library))
                except (AttributeError, ValueError):  # a library without trace_metrics
                    kernel = None
                _KERNELS[library] = kernel
            return _KERNELS[library]


def python_loop_kernel() -> MetricsKernel | None:
    """The kernel for a run whose loop ran in Python: that of ``trace_metrics.c`` built
    alone (:func:`~gpi_cosim.sim.native_library.metrics_library`), or None where it
    cannot be built (no compiler) or is not NumPy's bits."""
    from gpi_cosim.sim.native_library import metrics_library

    library = metrics_library()
    return None if library is None else metrics_kernel(library)


def _probed(kernel: MetricsKernel) -> MetricsKernel | None:
    """``kernel``, summing as this NumPy does (whole or buffered), if it then agrees bit for
    bit with NumPy on probe traces; else None. NumPy's buffer is its default meanwhile:
    a caller's larger one would hold every probe trace whole, hiding its blocks."""
    if kernel.keys != METRIC_KEYS:
        return None
    previous = np.setbufsize(DEFAULT_BUFFER)
    try:
        traces = _probe_traces()
        for kernel.buffered in (False, True):
            if all(_bits(*kernel(*trace)) == expected for trace, expected in traces):
                return kernel
    finally:
        np.setbufsize(previous)
    return None


def _probe_traces() -> list:
    """``((t, e, u), the bits of NumPy's metrics and peaks)`` of each probe trace."""
    rng = np.random.default_rng(23)
    traces = []
    for n in (1, 2, 7, 129, 1001, 4097, 20001):  # each branch of the pairwise sum, and
        t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, n))  # more than two 8192-term blocks
        e = rng.standard_normal(n) * 10.0 ** rng.uniform(-9.0, 1.0, n)
        u = rng.standard_normal(n) * 10.0 ** rng.uniform(-3.0, 3.0, n)
        traces.append(((t, e, u), _bits(trace_metrics(t, e, u), tail_peaks(t, e))))
    return traces


def _bits(metrics: dict, peaks: tuple[float, float]) -> bytes:
    return np.array([*metrics.values(), *peaks]).tobytes()
