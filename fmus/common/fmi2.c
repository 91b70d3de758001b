/* fmi2.c - FMI 2.0 entry points (Co-Simulation and Model Exchange) over fmi_core.
 * Shared by every plant; never edited per plant. */
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmi_core.h"

typedef struct {
    Instance core;                    /* first member: an fmi2Component is an Fmi2Instance* */
    fmi2CallbackFunctions callbacks;
} Fmi2Instance;

#define CORE(c) (&((Fmi2Instance *)(c))->core)

/* fmi2 loggers are printf-like: pass the message as a format with '%' escaped. */
static void fmi2_logger(const Instance *inst, CoreStatus status, const char *category,
                        const char *message)
{
    const Fmi2Instance *fi = (const Fmi2Instance *)inst;
    char escaped[1024];
    size_t i = 0;
    if (!fi->callbacks.logger) return;
    for (; *message && i + 2 < sizeof escaped; message++) {
        if (*message == '%') escaped[i++] = '%';
        escaped[i++] = *message;
    }
    escaped[i] = '\0';
    fi->callbacks.logger(fi->callbacks.componentEnvironment, inst->name, (fmi2Status)status,
                         category, escaped);
}

static fmi2Status status2(CoreStatus s) { return (fmi2Status)s; }

#define CHECK_INSTANCE(c) do { if (!(c)) return fmi2Error; } while (0)

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    (void)nCategories;
    (void)categories;
    CHECK_INSTANCE(c);
    CORE(c)->logging_on = loggingOn != fmi2False;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    Fmi2Instance *fi;
    bool is_cs = fmuType == fmi2CoSimulation;
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions) return NULL;
    fi = calloc(1, sizeof *fi);
    if (!fi) return NULL;
    fi->callbacks = *functions;
    if (!core_init(&fi->core, instanceName, is_cs, loggingOn != fmi2False, fmi2_logger)) {
        free(fi);
        return NULL;
    }
    if ((is_cs && !model_info.has_cs) || (!is_cs && !model_info.has_me)) {
        core_error(&fi->core, "fmi2Instantiate", "interface %s not provided by this FMU",
                   is_cs ? "Co-Simulation" : "Model Exchange");
        fmi2FreeInstance(fi);
        return NULL;
    }
    if (core_check_token(&fi->core, fmuGUID) != CORE_OK) {
        fmi2FreeInstance(fi);
        return NULL;
    }
    return fi;
}

void fmi2FreeInstance(fmi2Component c)
{
    if (!c) return;
    core_release(CORE(c));
    free(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    Instance *inst;
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    CHECK_INSTANCE(c);
    inst = CORE(c);
    if (core_require_mode(inst, "fmi2SetupExperiment", MODE_BIT(MODE_INSTANTIATED))) {
        return fmi2Error;
    }
    inst->v[model_info.vr_time] = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    CHECK_INSTANCE(c);
    return status2(core_enter_initialization(CORE(c), "fmi2EnterInitializationMode",
                                             CORE(c)->v[model_info.vr_time]));
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    CHECK_INSTANCE(c);
    return status2(core_exit_initialization(CORE(c), "fmi2ExitInitializationMode"));
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    CHECK_INSTANCE(c);
    return status2(core_terminate(CORE(c), "fmi2Terminate"));
}

fmi2Status fmi2Reset(fmi2Component c)
{
    CHECK_INSTANCE(c);
    return status2(core_reset(CORE(c), "fmi2Reset"));
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    CHECK_INSTANCE(c);
    return status2(core_get_real(CORE(c), "fmi2GetReal", vr, nvr, value));
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    CHECK_INSTANCE(c);
    return status2(core_set_real(CORE(c), "fmi2SetReal", vr, nvr, value));
}

/* This FMU has Real variables only. */
#define NO_VARIABLES_OF_TYPE(fn, type, value_type, constness)                                 \
    fmi2Status fn(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,                  \
                  constness value_type value[])                                                \
    {                                                                                          \
        (void)value;                                                                           \
        CHECK_INSTANCE(c);                                                                     \
        if (nvr == 0) return fmi2OK;                                                           \
        return status2(core_error(CORE(c), #fn, "unknown value reference %u (this FMU has "    \
                                  "no " type " variables)", vr ? vr[0] : 0u));                 \
    }

NO_VARIABLES_OF_TYPE(fmi2GetInteger, "Integer", fmi2Integer, )
NO_VARIABLES_OF_TYPE(fmi2GetBoolean, "Boolean", fmi2Boolean, )
NO_VARIABLES_OF_TYPE(fmi2GetString, "String", fmi2String, )
NO_VARIABLES_OF_TYPE(fmi2SetInteger, "Integer", fmi2Integer, const)
NO_VARIABLES_OF_TYPE(fmi2SetBoolean, "Boolean", fmi2Boolean, const)
NO_VARIABLES_OF_TYPE(fmi2SetString, "String", fmi2String, const)

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    CHECK_INSTANCE(c);
    return status2(core_get_snapshot(CORE(c), "fmi2GetFMUstate", FMUstate));
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    CHECK_INSTANCE(c);
    return status2(core_set_snapshot(CORE(c), "fmi2SetFMUstate", FMUstate));
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    CHECK_INSTANCE(c);
    return status2(core_free_snapshot(CORE(c), "fmi2FreeFMUstate", FMUstate));
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    (void)FMUstate;
    (void)size;
    CHECK_INSTANCE(c);
    return status2(core_unsupported(CORE(c), "fmi2SerializedFMUstateSize"));
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serialized[],
                                 size_t size)
{
    (void)FMUstate;
    (void)serialized;
    (void)size;
    CHECK_INSTANCE(c);
    return status2(core_unsupported(CORE(c), "fmi2SerializeFMUstate"));
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serialized[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    (void)serialized;
    (void)size;
    (void)FMUstate;
    CHECK_INSTANCE(c);
    return status2(core_unsupported(CORE(c), "fmi2DeSerializeFMUstate"));
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[])
{
    CHECK_INSTANCE(c);
    return status2(core_get_directional(CORE(c), "fmi2GetDirectionalDerivative", vUnknown_ref,
                                        nUnknown, vKnown_ref, nKnown, dvKnown, dvUnknown));
}

/* ---- Model Exchange ---- */

fmi2Status fmi2EnterEventMode(fmi2Component c)
{
    Instance *inst;
    CHECK_INSTANCE(c);
    inst = CORE(c);
    if (core_require_mode(inst, "fmi2EnterEventMode",
                          MODE_BIT(MODE_EVENT) | MODE_BIT(MODE_CONTINUOUS_TIME))) {
        return fmi2Error;
    }
    inst->mode = MODE_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo)
{
    bool states_changed;
    CoreStatus status;
    CHECK_INSTANCE(c);
    if (core_require_mode(CORE(c), "fmi2NewDiscreteStates", MODE_BIT(MODE_EVENT))) {
        return fmi2Error;
    }
    if (!eventInfo) return status2(core_error(CORE(c), "fmi2NewDiscreteStates", "NULL argument"));
    status = core_update_discrete(CORE(c), "fmi2NewDiscreteStates", &states_changed);
    memset(eventInfo, 0, sizeof *eventInfo);   /* one iteration suffices; no time events */
    eventInfo->valuesOfContinuousStatesChanged = states_changed ? fmi2True : fmi2False;
    return status2(status);
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c)
{
    CHECK_INSTANCE(c);
    if (core_require_mode(CORE(c), "fmi2EnterContinuousTimeMode", MODE_BIT(MODE_EVENT))) {
        return fmi2Error;
    }
    CORE(c)->mode = MODE_CONTINUOUS_TIME;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_INSTANCE(c);
    if (core_require_mode(CORE(c), "fmi2CompletedIntegratorStep",
                          MODE_BIT(MODE_CONTINUOUS_TIME))) {
        return fmi2Error;
    }
    if (enterEventMode) *enterEventMode = core_event_pending(CORE(c)) ? fmi2True : fmi2False;
    if (terminateSimulation) *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time)
{
    CHECK_INSTANCE(c);
    return status2(core_set_time(CORE(c), "fmi2SetTime", time));
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx)
{
    CHECK_INSTANCE(c);
    return status2(core_set_states(CORE(c), "fmi2SetContinuousStates", x, nx));
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx)
{
    CHECK_INSTANCE(c);
    return status2(core_get_derivatives(CORE(c), "fmi2GetDerivatives", derivatives, nx));
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni)
{
    CHECK_INSTANCE(c);
    return status2(core_get_event_indicators(CORE(c), "fmi2GetEventIndicators",
                                             eventIndicators, ni));
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx)
{
    CHECK_INSTANCE(c);
    return status2(core_get_states(CORE(c), "fmi2GetContinuousStates", x, nx));
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx)
{
    CHECK_INSTANCE(c);
    return status2(core_get_nominals(CORE(c), "fmi2GetNominalsOfContinuousStates", x_nominal, nx));
}

/* ---- Co-Simulation ---- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    CHECK_INSTANCE(c);
    return status2(core_unsupported(CORE(c), "fmi2SetRealInputDerivatives"));
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[], fmi2Real value[])
{
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    CHECK_INSTANCE(c);
    return status2(core_unsupported(CORE(c), "fmi2GetRealOutputDerivatives"));
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_INSTANCE(c);
    return status2(core_do_step(CORE(c), "fmi2DoStep", currentCommunicationPoint,
                                communicationStepSize));
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    CHECK_INSTANCE(c);
    return status2(core_error(CORE(c), "fmi2CancelStep", "doStep never returns pending"));
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    (void)s;
    (void)value;
    CHECK_INSTANCE(c);
    return status2(core_error(CORE(c), "fmi2GetStatus", "doStep never returns pending"));
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    CHECK_INSTANCE(c);
    if (s == fmi2LastSuccessfulTime && value) {
        *value = CORE(c)->v[model_info.vr_time];
        return fmi2OK;
    }
    return status2(core_error(CORE(c), "fmi2GetRealStatus", "unsupported status kind %d", (int)s));
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)s;
    (void)value;
    CHECK_INSTANCE(c);
    return status2(core_unsupported(CORE(c), "fmi2GetIntegerStatus"));
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    (void)s;
    (void)value;
    CHECK_INSTANCE(c);
    return status2(core_unsupported(CORE(c), "fmi2GetBooleanStatus"));
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    (void)s;
    (void)value;
    CHECK_INSTANCE(c);
    return status2(core_unsupported(CORE(c), "fmi2GetStringStatus"));
}
