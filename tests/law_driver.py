"""Run generated laws in Python and in C on the same inputs, and compare bits (stdlib only).

``python law_driver.py CASES.json`` — under any CPython from 3.8 on, without gpi-cosim,
NumPy or fmpy — reads what ``tests/test_law.py`` wrote: for each controller, the
generated Python source of each phase, the compiled C library of the same phases (with a
stub ``terms`` that returns the jets it is given), the law's constants, and sampled
inputs. It runs every case both ways and prints one JSON line: the cases compared and
the first that differs, if any. This is how the law's bit identity is checked on the
other interpreters found on the machine (the built-in ``sum`` of Python 3.12 is
compensated: a law that used it would differ there, and only there).
"""

import ctypes
import json
import math
import struct
import sys

FUNCTIONS = ("sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh",
             "exp", "log", "sqrt", "fabs")


def bits(value):
    return struct.unpack("<q", struct.pack("<d", value))[0]


def same(a, b):
    return (math.isnan(a) and math.isnan(b)) or bits(a) == bits(b)


def compiled(source):
    scope = {name: getattr(math, name) for name in FUNCTIONS}
    scope["math"] = math
    exec(compile(source, "<generated law>", "exec"), scope)
    return scope["sample"]


def array(values):
    values = list(values) or [0.0]
    return (ctypes.c_double * len(values))(*values)


def check(controller):
    library = ctypes.CDLL(controller["library"])
    library.set_jets.argtypes = [ctypes.POINTER(ctypes.c_double)]
    pointer = ctypes.POINTER(ctypes.c_double)
    library.run.argtypes = [ctypes.c_int, pointer, ctypes.c_double] + [pointer] * 5
    phases = [compiled(source) for source in controller["sources"]]
    order, compared = controller["order"], 0
    for case in controller["cases"]:
        jets = case["jets"]
        flat = [0.0] * (order * (order + 1))
        for k, row in enumerate(jets):
            for j, value in enumerate(row):
                flat[k * (order + 1) + j] = value
        library.set_jets(array(flat))
        memory, outputs = phases[case["phase"]](
            tuple(case["m"]), case["y"], tuple(case["d"]), tuple(case["r"]), tuple(case["g"]),
            case["low"], case["high"], controller["b"], tuple(controller["L"]),
            lambda y, rows=jets: rows)
        v = [case["low"], case["high"], *case["g"]]
        next_c, out_c = array([0.0] * len(memory)), array([0.0] * len(outputs))
        library.run(case["phase"], array(case["m"]), case["y"], array(case["d"]),
                    array(case["r"]), array(v), next_c, out_c)
        for where, python, c in (("memory", memory, next_c), ("outputs", outputs, out_c)):
            for i, value in enumerate(python):
                if not same(value, c[i]):
                    return compared, {"controller": controller["name"], "phase": case["phase"],
                                      "where": f"{where}[{i}]", "python": repr(value),
                                      "c": repr(c[i])}
        compared += 1
    return compared, None


def main(path):
    with open(path, encoding="utf-8") as handle:
        controllers = json.load(handle)
    total = 0
    for controller in controllers:
        compared, difference = check(controller)
        total += compared
        if difference is not None:
            print(json.dumps({"python": sys.version.split()[0], "compared": total,
                              "difference": difference}))
            return 1
    print(json.dumps({"python": sys.version.split()[0], "compared": total,
                      "difference": None}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
