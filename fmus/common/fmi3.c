/* fmi3.c - FMI 3.0 entry points (Co-Simulation and Model Exchange) over fmi_core.
 * Every function declared by fmi3Functions.h is defined; unsupported ones return fmi3Error
 * with a logged message. Shared by every plant; never edited per plant. */
#include <stdlib.h>

#include "fmi3Functions.h"
#include "fmi_core.h"

typedef struct {
    Instance core;                    /* first member: an fmi3Instance is an Fmi3Instance* */
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback log_message;
} Fmi3Instance;

#define CORE(c) (&((Fmi3Instance *)(c))->core)
#define CHECK_INSTANCE(c) do { if (!(c)) return fmi3Error; } while (0)

static void fmi3_logger(const Instance *inst, CoreStatus status, const char *category,
                        const char *message)
{
    const Fmi3Instance *fi = (const Fmi3Instance *)inst;
    if (fi->log_message) fi->log_message(fi->environment, (fmi3Status)status, category, message);
}

static fmi3Status status3(CoreStatus s) { return (fmi3Status)s; }

static fmi3Instance instantiate(fmi3String name, fmi3String token, bool is_cs, fmi3Boolean logging_on,
                                fmi3InstanceEnvironment environment, fmi3LogMessageCallback log)
{
    Fmi3Instance *fi = calloc(1, sizeof *fi);
    if (!fi) return NULL;
    fi->environment = environment;
    fi->log_message = log;
    if (!core_init(&fi->core, name, is_cs, logging_on, fmi3_logger)) {
        free(fi);
        return NULL;
    }
    if ((is_cs && !model_info.has_cs) || (!is_cs && !model_info.has_me)) {
        core_error(&fi->core, "fmi3Instantiate", "interface %s not provided by this FMU",
                   is_cs ? "Co-Simulation" : "Model Exchange");
        fmi3FreeInstance(fi);
        return NULL;
    }
    if (core_check_token(&fi->core, token) != CORE_OK) {
        fmi3FreeInstance(fi);
        return NULL;
    }
    return fi;
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    (void)nCategories;
    (void)categories;
    CHECK_INSTANCE(instance);
    CORE(instance)->logging_on = loggingOn;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    (void)resourcePath;
    (void)visible;
    return instantiate(instanceName, instantiationToken, false, loggingOn, instanceEnvironment,
                       logMessage);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible,
                                         fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
                                         fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate)
{
    (void)resourcePath;
    (void)visible;
    (void)eventModeUsed;
    (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;
    return instantiate(instanceName, instantiationToken, true, loggingOn, instanceEnvironment,
                       logMessage);
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName,
                                               fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible,
                                               fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instanceName;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    (void)clockUpdate;
    (void)lockPreemption;
    (void)unlockPreemption;
    if (logMessage) {
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateScheduledExecution: Scheduled Execution is not supported");
    }
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance)
{
    if (!instance) return;
    core_release(CORE(instance));
    free(instance);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    CHECK_INSTANCE(instance);
    return status3(core_enter_initialization(CORE(instance), "fmi3EnterInitializationMode",
                                             startTime));
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    CHECK_INSTANCE(instance);
    return status3(core_exit_initialization(CORE(instance), "fmi3ExitInitializationMode"));
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance)
{
    Instance *inst;
    CHECK_INSTANCE(instance);
    inst = CORE(instance);
    if (inst->is_cs) {
        return status3(core_error(inst, "fmi3EnterEventMode", "event mode is not supported in "
                                  "Co-Simulation by this FMU"));
    }
    if (core_require_mode(inst, "fmi3EnterEventMode",
                          MODE_BIT(MODE_EVENT) | MODE_BIT(MODE_CONTINUOUS_TIME))) {
        return fmi3Error;
    }
    inst->mode = MODE_EVENT;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance)
{
    CHECK_INSTANCE(instance);
    return status3(core_terminate(CORE(instance), "fmi3Terminate"));
}

fmi3Status fmi3Reset(fmi3Instance instance)
{
    CHECK_INSTANCE(instance);
    return status3(core_reset(CORE(instance), "fmi3Reset"));
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues)
{
    CHECK_INSTANCE(instance);
    if (nValues != nValueReferences) {
        return status3(core_error(CORE(instance), "fmi3GetFloat64", "nValues (%zu) != "
                                  "nValueReferences (%zu): all variables are scalars", nValues,
                                  nValueReferences));
    }
    return status3(core_get_real(CORE(instance), "fmi3GetFloat64", valueReferences,
                                 nValueReferences, values));
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues)
{
    CHECK_INSTANCE(instance);
    if (nValues != nValueReferences) {
        return status3(core_error(CORE(instance), "fmi3SetFloat64", "nValues (%zu) != "
                                  "nValueReferences (%zu): all variables are scalars", nValues,
                                  nValueReferences));
    }
    return status3(core_set_real(CORE(instance), "fmi3SetFloat64", valueReferences,
                                 nValueReferences, values));
}

/* This FMU has Float64 variables only: any other type is an unknown value reference. */
static fmi3Status no_such_type(fmi3Instance instance, const char *function,
                               const fmi3ValueReference vr[], size_t nvr)
{
    CHECK_INSTANCE(instance);
    if (nvr == 0) return fmi3OK;
    return status3(core_error(CORE(instance), function, "unknown value reference %u (this FMU "
                              "has Float64 variables only)", vr ? vr[0] : 0u));
}

#define GETTER(fn, T)                                                                          \
    fmi3Status fn(fmi3Instance instance, const fmi3ValueReference valueReferences[],           \
                  size_t nValueReferences, T values[], size_t nValues)                         \
    {                                                                                          \
        (void)values;                                                                          \
        (void)nValues;                                                                         \
        return no_such_type(instance, #fn, valueReferences, nValueReferences);                 \
    }
#define SETTER(fn, T)                                                                          \
    fmi3Status fn(fmi3Instance instance, const fmi3ValueReference valueReferences[],           \
                  size_t nValueReferences, const T values[], size_t nValues)                   \
    {                                                                                          \
        (void)values;                                                                          \
        (void)nValues;                                                                         \
        return no_such_type(instance, #fn, valueReferences, nValueReferences);                 \
    }

GETTER(fmi3GetFloat32, fmi3Float32)
GETTER(fmi3GetInt8, fmi3Int8)
GETTER(fmi3GetUInt8, fmi3UInt8)
GETTER(fmi3GetInt16, fmi3Int16)
GETTER(fmi3GetUInt16, fmi3UInt16)
GETTER(fmi3GetInt32, fmi3Int32)
GETTER(fmi3GetUInt32, fmi3UInt32)
GETTER(fmi3GetInt64, fmi3Int64)
GETTER(fmi3GetUInt64, fmi3UInt64)
GETTER(fmi3GetBoolean, fmi3Boolean)
GETTER(fmi3GetString, fmi3String)
SETTER(fmi3SetFloat32, fmi3Float32)
SETTER(fmi3SetInt8, fmi3Int8)
SETTER(fmi3SetUInt8, fmi3UInt8)
SETTER(fmi3SetInt16, fmi3Int16)
SETTER(fmi3SetUInt16, fmi3UInt16)
SETTER(fmi3SetInt32, fmi3Int32)
SETTER(fmi3SetUInt32, fmi3UInt32)
SETTER(fmi3SetInt64, fmi3Int64)
SETTER(fmi3SetUInt64, fmi3UInt64)
SETTER(fmi3SetBoolean, fmi3Boolean)
SETTER(fmi3SetString, fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, size_t valueSizes[], fmi3Binary values[],
                         size_t nValues)
{
    (void)valueSizes;
    (void)values;
    (void)nValues;
    return no_such_type(instance, "fmi3GetBinary", valueReferences, nValueReferences);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues)
{
    (void)valueSizes;
    (void)values;
    (void)nValues;
    return no_such_type(instance, "fmi3SetBinary", valueReferences, nValueReferences);
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Clock values[])
{
    (void)values;
    return no_such_type(instance, "fmi3GetClock", valueReferences, nValueReferences);
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Clock values[])
{
    (void)values;
    return no_such_type(instance, "fmi3SetClock", valueReferences, nValueReferences);
}

/* Every remaining function is unsupported: it logs and returns fmi3Error. */
#define UNSUPPORTED(name)                                                                      \
    do {                                                                                       \
        CHECK_INSTANCE(instance);                                                              \
        return status3(core_unsupported(CORE(instance), name));                                \
    } while (0)

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance,
                                               fmi3ValueReference valueReference,
                                               size_t *nDependencies)
{
    (void)valueReference;
    (void)nDependencies;
    UNSUPPORTED("fmi3GetNumberOfVariableDependencies");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[], size_t nDependencies)
{
    (void)dependent;
    (void)elementIndicesOfDependent;
    (void)independents;
    (void)elementIndicesOfIndependents;
    (void)dependencyKinds;
    (void)nDependencies;
    UNSUPPORTED("fmi3GetVariableDependencies");
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    CHECK_INSTANCE(instance);
    return status3(core_get_snapshot(CORE(instance), "fmi3GetFMUState", FMUState));
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    CHECK_INSTANCE(instance);
    return status3(core_set_snapshot(CORE(instance), "fmi3SetFMUState", FMUState));
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    CHECK_INSTANCE(instance);
    return status3(core_free_snapshot(CORE(instance), "fmi3FreeFMUState", FMUState));
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size)
{
    (void)FMUState;
    (void)size;
    UNSUPPORTED("fmi3SerializedFMUStateSize");
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size)
{
    (void)FMUState;
    (void)serializedState;
    (void)size;
    UNSUPPORTED("fmi3SerializeFMUState");
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState)
{
    (void)serializedState;
    (void)size;
    (void)FMUState;
    UNSUPPORTED("fmi3DeserializeFMUState");
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[],
                                        size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity)
{
    if (!instance) return fmi3Error;
    if (nSeed != nKnowns || nSensitivity != nUnknowns) {
        return status3(core_error(CORE(instance), "fmi3GetDirectionalDerivative",
                                  "nSeed and nSensitivity must equal nKnowns and nUnknowns "
                                  "(scalar variables)"));
    }
    return status3(core_get_directional(CORE(instance), "fmi3GetDirectionalDerivative",
                                        unknowns, nUnknowns, knowns, nKnowns, seed,
                                        sensitivity));
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns;
    (void)nUnknowns;
    (void)knowns;
    (void)nKnowns;
    (void)seed;
    (void)nSeed;
    (void)sensitivity;
    (void)nSensitivity;
    UNSUPPORTED("fmi3GetAdjointDerivative");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance)
{
    UNSUPPORTED("fmi3EnterConfigurationMode");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance)
{
    UNSUPPORTED("fmi3ExitConfigurationMode");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)intervals;
    (void)qualifiers;
    UNSUPPORTED("fmi3GetIntervalDecimal");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance,
                                   const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[],
                                   fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    (void)qualifiers;
    UNSUPPORTED("fmi3GetIntervalFraction");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)shifts;
    UNSUPPORTED("fmi3GetShiftDecimal");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[],
                                fmi3UInt64 resolutions[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    UNSUPPORTED("fmi3GetShiftFraction");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)intervals;
    UNSUPPORTED("fmi3SetIntervalDecimal");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance,
                                   const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    UNSUPPORTED("fmi3SetIntervalFraction");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)shifts;
    UNSUPPORTED("fmi3SetShiftDecimal");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    UNSUPPORTED("fmi3SetShiftFraction");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance)
{
    CHECK_INSTANCE(instance);
    return fmi3OK;   /* there are no discrete states */
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime)
{
    bool states_changed;
    CoreStatus status;
    CHECK_INSTANCE(instance);
    if (core_require_mode(CORE(instance), "fmi3UpdateDiscreteStates", MODE_BIT(MODE_EVENT))) {
        return fmi3Error;
    }
    status = core_update_discrete(CORE(instance), "fmi3UpdateDiscreteStates", &states_changed);
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = false;
    if (terminateSimulation) *terminateSimulation = false;
    if (nominalsOfContinuousStatesChanged) *nominalsOfContinuousStatesChanged = false;
    if (valuesOfContinuousStatesChanged) *valuesOfContinuousStatesChanged = states_changed;
    if (nextEventTimeDefined) *nextEventTimeDefined = false;
    if (nextEventTime) *nextEventTime = 0.0;
    return status3(status);
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance)
{
    CHECK_INSTANCE(instance);
    if (CORE(instance)->is_cs) {
        return status3(core_error(CORE(instance), "fmi3EnterContinuousTimeMode",
                                  "instance is not Model Exchange"));
    }
    if (core_require_mode(CORE(instance), "fmi3EnterContinuousTimeMode", MODE_BIT(MODE_EVENT))) {
        return fmi3Error;
    }
    CORE(instance)->mode = MODE_CONTINUOUS_TIME;
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_INSTANCE(instance);
    if (core_require_mode(CORE(instance), "fmi3CompletedIntegratorStep",
                          MODE_BIT(MODE_CONTINUOUS_TIME))) {
        return fmi3Error;
    }
    if (enterEventMode) *enterEventMode = core_event_pending(CORE(instance));
    if (terminateSimulation) *terminateSimulation = false;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time)
{
    CHECK_INSTANCE(instance);
    return status3(core_set_time(CORE(instance), "fmi3SetTime", time));
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    CHECK_INSTANCE(instance);
    return status3(core_set_states(CORE(instance), "fmi3SetContinuousStates", continuousStates,
                                   nContinuousStates));
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates)
{
    CHECK_INSTANCE(instance);
    return status3(core_get_derivatives(CORE(instance), "fmi3GetContinuousStateDerivatives",
                                        derivatives, nContinuousStates));
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators)
{
    CHECK_INSTANCE(instance);
    return status3(core_get_event_indicators(CORE(instance), "fmi3GetEventIndicators",
                                             eventIndicators, nEventIndicators));
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    CHECK_INSTANCE(instance);
    return status3(core_get_states(CORE(instance), "fmi3GetContinuousStates", continuousStates,
                                   nContinuousStates));
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates)
{
    CHECK_INSTANCE(instance);
    return status3(core_get_nominals(CORE(instance), "fmi3GetNominalsOfContinuousStates",
                                     nominals, nContinuousStates));
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators)
{
    CHECK_INSTANCE(instance);
    if (!nEventIndicators) {
        return status3(core_error(CORE(instance), "fmi3GetNumberOfEventIndicators", "NULL argument"));
    }
    *nEventIndicators = model_info.n_event_indicators;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates)
{
    CHECK_INSTANCE(instance);
    if (!nContinuousStates) {
        return status3(core_error(CORE(instance), "fmi3GetNumberOfContinuousStates",
                                  "NULL argument"));
    }
    *nContinuousStates = model_info.n_states;
    return fmi3OK;
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance)
{
    CHECK_INSTANCE(instance);
    if (core_require_mode(CORE(instance), "fmi3EnterStepMode", MODE_BIT(MODE_STEP))) {
        return fmi3Error;
    }
    return fmi3OK;   /* without event mode the instance is in step mode after initialization */
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance,
                                    const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues)
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)orders;
    (void)values;
    (void)nValues;
    UNSUPPORTED("fmi3GetOutputDerivatives");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    CoreStatus status;
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_INSTANCE(instance);
    status = core_do_step(CORE(instance), "fmi3DoStep", currentCommunicationPoint,
                          communicationStepSize);
    if (eventHandlingNeeded) *eventHandlingNeeded = false;
    if (terminateSimulation) *terminateSimulation = false;
    if (earlyReturn) *earlyReturn = false;
    if (lastSuccessfulTime) *lastSuccessfulTime = CORE(instance)->v[model_info.vr_time];
    return status3(status);
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime)
{
    (void)clockReference;
    (void)activationTime;
    UNSUPPORTED("fmi3ActivateModelPartition");
}
