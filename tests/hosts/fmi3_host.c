/* A minimal FMI 3.0 Co-Simulation host in plain C (see fmi2_host.c): dlopen,
 * fmi3InstantiateCoSimulation, a start value, initialization, DoStep, GetFloat64,
 * FreeInstance; neither libm nor Python loaded.
 *   fmi3_host LIBRARY TOKEN RESOURCE_PATH START_VR START_VALUE OUT_VR STEPS H */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>

#include "fmi3Functions.h"

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                   fmi3String message)
{
    (void)env; (void)status; (void)category;
    fprintf(stderr, "fmu: %s\n", message);
}

#define SYMBOL(type, name) type *name = (type *)dlsym(library, #name); \
    if (!name) { fprintf(stderr, "missing %s\n", #name); return 3; }

int main(int argc, char **argv)
{
    if (argc != 9) { fprintf(stderr, "usage: see the source\n"); return 2; }
    void *library = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!library) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 4; }
    SYMBOL(fmi3InstantiateCoSimulationTYPE, fmi3InstantiateCoSimulation)
    SYMBOL(fmi3SetFloat64TYPE, fmi3SetFloat64)
    SYMBOL(fmi3GetFloat64TYPE, fmi3GetFloat64)
    SYMBOL(fmi3EnterInitializationModeTYPE, fmi3EnterInitializationMode)
    SYMBOL(fmi3ExitInitializationModeTYPE, fmi3ExitInitializationMode)
    SYMBOL(fmi3DoStepTYPE, fmi3DoStep)
    SYMBOL(fmi3TerminateTYPE, fmi3Terminate)
    SYMBOL(fmi3FreeInstanceTYPE, fmi3FreeInstance)
    fmi3Instance c = fmi3InstantiateCoSimulation("host", argv[2], argv[3], fmi3False,
                                                 fmi3False, fmi3False, fmi3False, NULL, 0,
                                                 NULL, logger, NULL);
    if (!c) { fprintf(stderr, "fmi3InstantiateCoSimulation failed\n"); return 5; }
    fmi3ValueReference start_vr = (fmi3ValueReference)atoi(argv[4]);
    fmi3ValueReference out_vr = (fmi3ValueReference)atoi(argv[6]);
    fmi3Float64 start = atof(argv[5]), h = atof(argv[8]), value = 0.0;
    fmi3Boolean event, terminate, early;
    fmi3Float64 last;
    long steps = atol(argv[7]), k;
    if (fmi3SetFloat64(c, &start_vr, 1, &start, 1) > fmi3Warning
        || fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0) > fmi3Warning
        || fmi3ExitInitializationMode(c) > fmi3Warning) {
        fprintf(stderr, "initialization failed\n");
        return 6;
    }
    for (k = 0; k < steps; k++) {
        if (fmi3DoStep(c, (fmi3Float64)k * h, h, fmi3True, &event, &terminate, &early,
                       &last) > fmi3Warning) {
            fprintf(stderr, "fmi3DoStep failed at step %ld\n", k);
            return 7;
        }
        if ((k + 1) % 100 == 0) {
            fmi3GetFloat64(c, &out_vr, 1, &value, 1);
            printf("%.17g\n", value);
        }
    }
    fmi3Terminate(c);
    fmi3FreeInstance(c);
    dlclose(library);
    printf("ok\n");
    return 0;
}
