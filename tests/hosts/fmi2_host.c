/* A minimal FMI 2.0 Co-Simulation host in plain C, as fmuCheck or Dymola load an FMU:
 * dlopen, fmi2Instantiate, a start value, SetupExperiment, initialization, DoStep,
 * GetReal, FreeInstance. It links neither libm nor Python, so an FMU whose binary uses
 * libm without declaring it fails to load here.
 *   fmi2_host LIBRARY GUID RESOURCE_URI START_VR START_VALUE OUT_VR STEPS H
 * prints the output after each 100th step, then "ok". */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    (void)env; (void)name; (void)status; (void)category;
    fprintf(stderr, "fmu: %s\n", message);
}

#define SYMBOL(type, name) type *name = (type *)dlsym(library, #name); \
    if (!name) { fprintf(stderr, "missing %s\n", #name); return 3; }

int main(int argc, char **argv)
{
    if (argc != 9) { fprintf(stderr, "usage: see the source\n"); return 2; }
    void *library = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!library) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 4; }
    SYMBOL(fmi2InstantiateTYPE, fmi2Instantiate)
    SYMBOL(fmi2SetRealTYPE, fmi2SetReal)
    SYMBOL(fmi2GetRealTYPE, fmi2GetReal)
    SYMBOL(fmi2SetupExperimentTYPE, fmi2SetupExperiment)
    SYMBOL(fmi2EnterInitializationModeTYPE, fmi2EnterInitializationMode)
    SYMBOL(fmi2ExitInitializationModeTYPE, fmi2ExitInitializationMode)
    SYMBOL(fmi2DoStepTYPE, fmi2DoStep)
    SYMBOL(fmi2TerminateTYPE, fmi2Terminate)
    SYMBOL(fmi2FreeInstanceTYPE, fmi2FreeInstance)
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("host", fmi2CoSimulation, argv[2], argv[3], &callbacks,
                                      fmi2False, fmi2False);
    if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 5; }
    fmi2ValueReference start_vr = (fmi2ValueReference)atoi(argv[4]);
    fmi2ValueReference out_vr = (fmi2ValueReference)atoi(argv[6]);
    fmi2Real start = atof(argv[5]), h = atof(argv[8]), value = 0.0;
    long steps = atol(argv[7]), k;
    if (fmi2SetReal(c, &start_vr, 1, &start) > fmi2Warning
        || fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) > fmi2Warning
        || fmi2EnterInitializationMode(c) > fmi2Warning
        || fmi2ExitInitializationMode(c) > fmi2Warning) {
        fprintf(stderr, "initialization failed\n");
        return 6;
    }
    for (k = 0; k < steps; k++) {
        if (fmi2DoStep(c, (fmi2Real)k * h, h, fmi2True) > fmi2Warning) {
            fprintf(stderr, "fmi2DoStep failed at step %ld\n", k);
            return 7;
        }
        if ((k + 1) % 100 == 0) {
            fmi2GetReal(c, &out_vr, 1, &value);
            printf("%.17g\n", value);
        }
    }
    fmi2Terminate(c);
    fmi2FreeInstance(c);
    dlclose(library);
    printf("ok\n");
    return 0;
}
