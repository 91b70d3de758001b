"""Cost of one sample of an exported controller FMU against one Python controller step.

For each case the scenario's controller is exported (:func:`gpi_cosim.export.
export_controller`, FMI 2.0 Co-Simulation) and fed the angles of the scenario's own
closed-loop run, sample by sample, in the same run as the baseline:

- baseline: the Python controller, ``build_controller(scenario).step(y, None, ref)``, with
  the reference tuples precomputed on the grid as the loop does;
- FMU: one sample as a host takes it, ``fmi2SetReal(y)``, ``fmi2GetReal(u)``,
  ``fmi2DoStep(t_k, h)``, through the raw ctypes functions of fmpy's ``FMU2Slave``
  (``_functions``), bound once to preallocated arrays as ``gpi_cosim.fmi`` binds the
  plant's hot path; the FMU evaluates its built-in smooth step itself;
- the same sample through ``FMU2Slave``'s methods ``setReal``, ``getReal``, ``doStep``;
- the bare C cost: the same three calls from a small C host compiled here (skipped when
  no C compiler is found), i.e. the controller's arithmetic without Python.

The FMU computes the sample at GetReal (``u`` from ``y(t_k)``) and again at doStep (which
commits it), so its C cost is about two evaluations of the law. The built-in plants are
in SI, so ``y`` goes in as the trace has it. Each figure is the best of 5 repeats of
about ``--samples`` samples (whole runs of the trace, the FMU reset between runs,
untimed); an untimed pass first checks that the FMU gives the Python controller's ``u``.
Prints µs per sample and the ratio FMU / Python.

Usage: python bench/controller_fmu.py [--samples N]
"""

from __future__ import annotations

import argparse
import ctypes
import shutil
import subprocess
import sys
import tempfile
import time
from functools import partial
from pathlib import Path

import fmpy
import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2True

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # this checkout's gpi_cosim, not an older installed one

from gpi_cosim import load_scenario  # noqa: E402
from gpi_cosim.config.overrides import apply_overrides, parse_override  # noqa: E402
from gpi_cosim.export import export_controller  # noqa: E402
from gpi_cosim.fmi.adapters import FMI_FAILURE  # noqa: E402
from gpi_cosim.sim.loop import build_controller, simulate  # noqa: E402

SCENARIOS = ROOT / "scenarios"
#: (label, scenario file, --set overrides)
CASES = (("paper_single_link", "paper_single_link.toml", ()),
         ("flexible_joint", "flexible_joint.toml", ()),
         ("paper_single_link", "paper_single_link.toml", ("controller.kind=gpi_observer",)))
REPEATS = 5

#: A plain FMI 2.0 host: best of REPEATS over RUNS runs of the angles in YFILE, in µs.
C_HOST = r"""
#define _POSIX_C_SOURCE 199309L
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c,
                   fmi2String m, ...) { (void)e; (void)n; (void)s; (void)c;
                   fprintf(stderr, "fmu: %s\n", m); }
#define SYM(type, name) type *name = (type *)dlsym(lib, #name); if (!name) return 3;

int main(int argc, char **argv)
{   /* LIBRARY GUID RESOURCES VR_Y VR_U H YFILE ROWS RUNS REPEATS */
    if (argc != 11) return 2;
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL); if (!lib) return 4;
    SYM(fmi2InstantiateTYPE, fmi2Instantiate) SYM(fmi2SetRealTYPE, fmi2SetReal)
    SYM(fmi2GetRealTYPE, fmi2GetReal) SYM(fmi2DoStepTYPE, fmi2DoStep)
    SYM(fmi2ResetTYPE, fmi2Reset) SYM(fmi2SetupExperimentTYPE, fmi2SetupExperiment)
    SYM(fmi2EnterInitializationModeTYPE, fmi2EnterInitializationMode)
    SYM(fmi2ExitInitializationModeTYPE, fmi2ExitInitializationMode)
    SYM(fmi2FreeInstanceTYPE, fmi2FreeInstance)
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("bench", fmi2CoSimulation, argv[2], argv[3], &cb,
                                      fmi2False, fmi2False);
    if (!c) return 5;
    fmi2ValueReference vy = (fmi2ValueReference)atoi(argv[4]);
    fmi2ValueReference vu = (fmi2ValueReference)atoi(argv[5]);
    double h = atof(argv[6]), u = 0.0, best = 1e300;
    long rows = atol(argv[8]), runs = atol(argv[9]), repeats = atol(argv[10]), r, j, k;
    double *y = malloc(sizeof(double) * (size_t)rows);
    FILE *f = fopen(argv[7], "rb");
    if (!y || !f || fread(y, sizeof(double), (size_t)rows, f) != (size_t)rows) return 6;
    fclose(f);
    for (r = 0; r < repeats; r++) {
        double total = 0.0;
        for (j = 0; j < runs; j++) {
            struct timespec a, b;
            if (fmi2Reset(c) || fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0)
                || fmi2EnterInitializationMode(c) || fmi2ExitInitializationMode(c)) return 7;
            clock_gettime(CLOCK_MONOTONIC, &a);
            for (k = 0; k < rows; k++) {
                if (fmi2SetReal(c, &vy, 1, &y[k]) > fmi2Warning
                    || fmi2GetReal(c, &vu, 1, &u) > fmi2Warning
                    || fmi2DoStep(c, (double)k * h, h, fmi2True) > fmi2Warning) return 8;
            }
            clock_gettime(CLOCK_MONOTONIC, &b);
            total += (double)(b.tv_sec - a.tv_sec) + 1e-9 * (double)(b.tv_nsec - a.tv_nsec);
        }
        if (total < best) best = total;
    }
    fmi2FreeInstance(c);
    printf("%.6f %.17g\n", 1e6 * best / (double)(rows * runs), u);
    return 0;
}
"""


def scenario_of(file: str, overrides: tuple[str, ...]):
    """The scenario ``file`` of ``scenarios/`` with its ``--set`` overrides applied."""
    scenario = load_scenario(SCENARIOS / file)
    if not overrides:
        return scenario
    data = scenario.data
    apply_overrides(data, (parse_override(text) for text in overrides), file)
    return load_scenario(data, name=scenario.name, folder=scenario.folder, label=file)


def best_microseconds(run, runs: int, samples: int) -> float:
    """Best of :data:`REPEATS` of ``runs`` calls of ``run() -> seconds``, in µs/sample."""
    return min(sum(run() for _ in range(runs)) for _ in range(REPEATS)) / samples * 1e6


def python_run(controller, ys: list[float], refs: list[tuple]) -> float:
    """Seconds for one run of the Python controller over ``ys`` (reset untimed)."""
    controller.reset()
    step = controller.step
    start = time.perf_counter()
    for y, ref in zip(ys, refs, strict=True):
        step(y, None, ref)
    return time.perf_counter() - start


class ControllerFMU:
    """An exported controller FMU, instantiated once, its hot calls bound once."""

    def __init__(self, path: Path, h: float):
        self.description = read_model_description(str(path))
        self.unzipped = extract(str(path))
        md = self.description
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self.unzipped,
                             modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName="bench")
        self.fmu.instantiate()
        refs = {v.name: v.valueReference for v in md.modelVariables}
        self.vr_y, self.vr_u, self.h = refs["y"], refs["u"], h
        functions, component = self.fmu._functions, ctypes.c_void_p(self.fmu.component)
        self.y, self.u = (ctypes.c_double * 1)(), (ctypes.c_double * 1)()
        self.set_y = partial(functions["fmi2SetReal"], component,
                             (ctypes.c_uint * 1)(self.vr_y), ctypes.c_size_t(1), self.y)
        self.get_u = partial(functions["fmi2GetReal"], component,
                             (ctypes.c_uint * 1)(self.vr_u), ctypes.c_size_t(1), self.u)
        self.do_step = partial(functions["fmi2DoStep"], component)

    def restart(self) -> None:
        """Back to sample 0 at t = 0 (fmi2Reset, setup, initialization)."""
        fmu = self.fmu
        fmu.reset()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()

    def raw_run(self, ys: list[float], record: list | None = None) -> float:
        """Seconds for one run over ``ys`` through the bound ctypes calls."""
        self.restart()
        set_y, get_u, do_step, y, u, h = self.set_y, self.get_u, self.do_step, self.y, \
            self.u, self.h
        start = time.perf_counter()
        for k, value in enumerate(ys):
            y[0] = value
            if set_y() >= FMI_FAILURE or get_u() >= FMI_FAILURE or \
                    do_step(k * h, h, fmi2True) >= FMI_FAILURE:
                raise RuntimeError(f"controller FMU failed at sample {k}")
            if record is not None:
                record.append(u[0])
        return time.perf_counter() - start

    def method_run(self, ys: list[float]) -> float:
        """Seconds for one run over ``ys`` through FMU2Slave's setReal, getReal, doStep."""
        self.restart()
        fmu, vr_y, vr_u, h = self.fmu, [self.vr_y], [self.vr_u], self.h
        start = time.perf_counter()
        for k, value in enumerate(ys):
            fmu.setReal(vr_y, [value])
            fmu.getReal(vr_u)
            fmu.doStep(k * h, h)
        return time.perf_counter() - start

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.unzipped, ignore_errors=True)


def compile_host(folder: Path) -> Path | None:
    """The C host of :data:`C_HOST`, compiled with -O2; None without a C compiler."""
    compiler = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if compiler is None:
        return None
    source, out = folder / "host.c", folder / "host"
    source.write_text(C_HOST, encoding="utf-8")
    headers = Path(fmpy.__file__).parent / "c-code"
    done = subprocess.run([compiler, "-O2", "-std=c99", f"-I{headers}", str(source), "-o",
                           str(out), "-ldl"], capture_output=True, text=True)
    return out if done.returncode == 0 else None


def c_microseconds(host: Path | None, fmu: ControllerFMU, ys: list[float], runs: int,
                   folder: Path) -> float | None:
    """µs per sample of the C host on the FMU's binary (None without a host)."""
    if host is None:
        return None
    md = fmu.description
    library = next(Path(fmu.unzipped, "binaries").rglob(
        f"{md.coSimulation.modelIdentifier}.so"), None)
    if library is None:
        return None
    yfile = folder / "y.bin"
    yfile.write_bytes((ctypes.c_double * len(ys))(*ys))
    resources = Path(fmu.unzipped, "resources").as_uri()
    done = subprocess.run([str(host), str(library), md.guid, resources, str(fmu.vr_y),
                           str(fmu.vr_u), repr(fmu.h), str(yfile), str(len(ys)), str(runs),
                           str(REPEATS)], capture_output=True, text=True, timeout=120)
    return float(done.stdout.split()[0]) if done.returncode == 0 else None


def measure(label: str, file: str, overrides: tuple[str, ...], samples: int, host,
            folder: Path) -> dict:
    """One row of the table: the case's timings in µs/sample and the check max |Δu|."""
    scenario = scenario_of(file, overrides)
    controller = build_controller(scenario)
    if controller.needs_velocity:
        raise SystemExit(f"{label}: needs measured derivatives, which this bench does not feed")
    h = scenario.controller.sample_period
    ys = simulate(scenario).trace["output"].tolist()
    grid = [scenario.simulation.start_time + k * h for k in range(len(ys))]
    targets = scenario.reference.evaluate(np.asarray(grid), controller.reference_order)
    refs = list(zip(*(np.broadcast_to(v, len(grid)).tolist() for v in targets), strict=True))
    out = folder / f"{scenario.controller.kind}_{label}" / "controller.fmu"
    fmu = ControllerFMU(export_controller(scenario, out), h)
    try:
        controller.reset()
        python_u = [controller.step(y, None, ref) for y, ref in zip(ys, refs, strict=True)]
        fmu_u: list[float] = []
        fmu.raw_run(ys, fmu_u)
        runs = max(1, round(samples / len(ys)))
        total = runs * len(ys)
        row = {"kind": scenario.controller.kind, "scenario": label,
               "order": controller.order, "du": max(abs(a - b) for a, b in
                                                     zip(python_u, fmu_u, strict=True))}
        row["python"] = best_microseconds(partial(python_run, controller, ys, refs), runs,
                                          total)
        row["fmu"] = best_microseconds(partial(fmu.raw_run, ys), runs, total)
        row["methods"] = best_microseconds(partial(fmu.method_run, ys), runs, total)
        row["c"] = c_microseconds(host, fmu, ys, runs, folder)
    finally:
        fmu.close()
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=20000,
                        help="samples per repeat, rounded to whole runs (default 20000)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-controller-fmu-") as tmp:
        folder = Path(tmp)
        host = compile_host(folder)
        rows = [measure(label, file, overrides, args.samples, host, folder)
                for label, file, overrides in CASES]
    print("µs per sample (best of 5); FMU: SetReal y + GetReal u + DoStep, ctypes bound once")
    header = (f"{'kind':<13} {'scenario':<18} {'n':>2} {'Python':>8} {'FMU':>8} "
              f"{'FMU/Py':>7} {'fmpy API':>9} {'C host':>7} {'max|du|':>8}")
    print(header)
    print("-" * len(header))
    for r in rows:
        c = f"{r['c']:7.3f}" if r["c"] is not None else f"{'n/a':>7}"
        print(f"{r['kind']:<13} {r['scenario']:<18} {r['order']:>2} {r['python']:8.2f} "
              f"{r['fmu']:8.2f} {r['fmu'] / r['python']:7.3f} {r['methods']:9.2f} {c} "
              f"{r['du']:8.1e}")
    print("FMU/Py: FMU (ctypes) / Python step; fmpy API: the same sample through FMU2Slave's\n"
          "setReal, getReal, doStep; C host: the same three calls from C (the law, computed\n"
          "twice: at GetReal and at DoStep); max|du|: |u_FMU - u_Python| over a run (check)")


if __name__ == "__main__":
    main()
