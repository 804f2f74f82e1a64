/*
 * The FMI 3.0 layer of every native ipoc_cosim FMU (Co-Simulation and Model Exchange), written once, beside the
 * FMI 2.0 one (fmi2_glue.c).
 *
 * It is a translation of FMI 3.0 calls onto the FMI 2.0 layer, which owns the instance, the state machine, the
 * checks of the variable table, FMU state, directional derivatives and logging: fmi2_glue.c is compiled into this
 * file (one translation unit) with FMI2_FUNCTION_PREFIX = <model identifier>_fmi2_ and hidden visibility, so the
 * binary exports only the fmi3* functions, and an FMI 3.0 FMU behaves as the FMI 2.0 one does, bit for bit.
 * What FMI 3.0 adds here:
 *
 *  - arrays: a variable of config.h's FMI3_SIZES with size n > 1 is an FMI 3.0 array (K, s_min, s_max, Q) whose
 *    value reference is that of its first element; its n values are the table's n consecutive Reals (row-major).
 *    Value references inside an array (size 0) are not FMI 3.0 variables and are refused;
 *  - the independent variable time, value reference FMI3_TIME_VR (after the table), read-only;
 *  - Float64/Boolean with FMI 3.0's nValues; the FMI 3.0 instantiation functions, initialization with the
 *    experiment's times, step mode, fmi3DoStep's extra outputs (no events, no early return);
 *  - the FMI 3.0 functions for what these FMUs do not have (integer, Float32, binary, clocks, configuration mode,
 *    adjoint derivatives, variable dependencies, Scheduled Execution): an error naming the function, or fmi3OK
 *    when asked for nothing.
 *
 * Error messages are those of the FMI 2.0 layer (they name the fmi2 function that refused, e.g. "fmi2DoStep:
 * currentCommunicationPoint ..."), sent through the FMI 3.0 logMessage callback with status fmi3Error.
 */
#include "config.h"

/* the FMI 2.0 layer: internal names, not exported */
#define IPOC_INNER_PASTE_(a, b) a##b
#define IPOC_INNER_PASTE(a, b) IPOC_INNER_PASTE_(a, b)
#define FMI2_FUNCTION_PREFIX IPOC_INNER_PASTE(MODEL_IDENTIFIER, _fmi2_)
#if (defined(__GNUC__) || defined(__clang__)) && !defined(_WIN32)
#define FMI2_Export __attribute__((visibility("hidden")))
#else
#define FMI2_Export
#endif
#include "fmi2_glue.c"

#include "fmi3_api.h"

static const int FMI3_SIZE[N_VARIABLES] = {FMI3_SIZES};
#define FMI3_TIME_VR ((fmi3ValueReference)N_VARIABLES)

/* What the FMI 2.0 layer's logger callback carries: the FMI 3.0 environment and callback. */
typedef struct {
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback log_message;
} Fmi3Environment;

static void forward_log(fmi2ComponentEnvironment env, fmi2String instanceName, fmi2Status status,
                        fmi2String category, fmi2String message, ...)
{
    (void)instanceName;
    const Fmi3Environment *e = (const Fmi3Environment *)env;
    if (e == NULL || e->log_message == NULL)
        return;
    char text[1024];
    FORMAT_VARARGS(text, message);
    /* fmi2OK..fmi2Fatal are fmi3OK..fmi3Fatal */
    e->log_message(e->environment, status <= fmi2Fatal ? (fmi3Status)status : fmi3Error, category, text);
}

static fmi3Instance instantiate(fmi3String instanceName, fmi2Type type, fmi3String token, fmi3Boolean loggingOn,
                                fmi3InstanceEnvironment environment, fmi3LogMessageCallback logMessage)
{
    Fmi3Environment *e = (Fmi3Environment *)malloc(sizeof *e);
    if (e == NULL)
        return NULL;
    e->environment = environment;
    e->log_message = logMessage;
    fmi2CallbackFunctions cb = {forward_log, NULL, NULL, NULL, e};
    fmi2Component c = fmi2Instantiate(instanceName, type, token, NULL, &cb, fmi2False,
                                      loggingOn ? fmi2True : fmi2False);
    if (c == NULL)
        free(e);
    return c;
}

static fmi3Status status3(fmi2Status s) { return s <= fmi2Fatal ? (fmi3Status)s : fmi3Error; }

#define INSTANCE                                                                                     \
    Instance *inst = (Instance *)instance;                                                          \
    if (inst == NULL)                                                                               \
        return fmi3Error

/* The table's value references of the FMI 3.0 variables vrs[] (arrays expanded, row-major), malloc'ed in *out
 * (*n of them); fails naming a value reference that is no FMI 3.0 variable or a count that is not nValues. */
static fmi3Status expand(Instance *inst, const char *function, const fmi3ValueReference vrs[], size_t nvr,
                         size_t nValues, fmi2ValueReference **out, size_t *n)
{
    size_t total = 0;
    *out = NULL;
    *n = 0;
    if (nvr > 0 && vrs == NULL)
        return (fmi3Status)instance_fail(inst, "%s: valueReferences must not be NULL", function);
    for (size_t i = 0; i < nvr; ++i) {
        if (vrs[i] >= (fmi3ValueReference)N_VARIABLES || FMI3_SIZE[vrs[i]] == 0)
            return (fmi3Status)instance_fail(inst, "%s: no variable with value reference %u in this FMI 3.0 FMU "
                                             "(an element of an array is set or got through the array's value "
                                             "reference)", function, (unsigned)vrs[i]);
        total += (size_t)FMI3_SIZE[vrs[i]];
    }
    if (total != nValues)
        return (fmi3Status)instance_fail(inst, "%s: the %lu value references hold %lu values, nValues is %lu",
                                         function, (unsigned long)nvr, (unsigned long)total,
                                         (unsigned long)nValues);
    *out = (fmi2ValueReference *)malloc((total > 0 ? total : 1) * sizeof **out);
    if (*out == NULL)
        return (fmi3Status)instance_fail(inst, "%s: out of memory", function);
    for (size_t i = 0; i < nvr; ++i)
        for (int k = 0; k < FMI3_SIZE[vrs[i]]; ++k)
            (*out)[(*n)++] = vrs[i] + (fmi2ValueReference)k;
    return fmi3OK;
}

/* ---- common functions --------------------------------------------------------------------------------- */

FMI3_FUNCTION(const char *, fmi3GetVersion)(void) { return fmi3Version; }

FMI3_FUNCTION(fmi3Status, fmi3SetDebugLogging)(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                                               const fmi3String categories[])
{
    return status3(fmi2SetDebugLogging(instance, loggingOn ? fmi2True : fmi2False, nCategories, categories));
}

FMI3_FUNCTION(fmi3Instance, fmi3InstantiateModelExchange)(fmi3String instanceName, fmi3String instantiationToken,
                                                          fmi3String resourcePath, fmi3Boolean visible,
                                                          fmi3Boolean loggingOn,
                                                          fmi3InstanceEnvironment instanceEnvironment,
                                                          fmi3LogMessageCallback logMessage)
{
    (void)resourcePath;
    (void)visible;
    return instantiate(instanceName, fmi2ModelExchange, instantiationToken, loggingOn, instanceEnvironment,
                       logMessage);
}

FMI3_FUNCTION(fmi3Instance, fmi3InstantiateCoSimulation)(fmi3String instanceName, fmi3String instantiationToken,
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
    (void)earlyReturnAllowed; /* a step never returns early */
    (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate; /* providesIntermediateUpdate="false" */
    if (eventModeUsed) {      /* hasEventMode="false" */
        if (logMessage != NULL)
            logMessage(instanceEnvironment, fmi3Error, "logStatusError", "fmi3InstantiateCoSimulation: "
                       "eventModeUsed = true, but this FMU has no event mode (hasEventMode=\"false\")");
        return NULL;
    }
    return instantiate(instanceName, fmi2CoSimulation, instantiationToken, loggingOn, instanceEnvironment,
                       logMessage);
}

FMI3_FUNCTION(fmi3Instance, fmi3InstantiateScheduledExecution)(fmi3String instanceName,
                                                               fmi3String instantiationToken,
                                                               fmi3String resourcePath, fmi3Boolean visible,
                                                               fmi3Boolean loggingOn,
                                                               fmi3InstanceEnvironment instanceEnvironment,
                                                               fmi3LogMessageCallback logMessage,
                                                               fmi3ClockUpdateCallback clockUpdate,
                                                               fmi3LockPreemptionCallback lockPreemption,
                                                               fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    (void)clockUpdate;
    (void)lockPreemption;
    (void)unlockPreemption;
    if (logMessage != NULL)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError", "fmi3InstantiateScheduledExecution: this FMU "
                   "is Co-Simulation and Model Exchange only");
    (void)instanceName;
    return NULL;
}

FMI3_FUNCTION(void, fmi3FreeInstance)(fmi3Instance instance)
{
    Instance *inst = (Instance *)instance;
    if (inst == NULL)
        return;
    void *environment = inst->callbacks.componentEnvironment;
    fmi2FreeInstance(inst);
    free(environment);
}

FMI3_FUNCTION(fmi3Status, fmi3EnterInitializationMode)(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    fmi2Status s = fmi2SetupExperiment(instance, toleranceDefined ? fmi2True : fmi2False, tolerance, startTime,
                                       stopTimeDefined ? fmi2True : fmi2False, stopTime);
    return status3(s != fmi2OK ? s : fmi2EnterInitializationMode(instance));
}

FMI3_FUNCTION(fmi3Status, fmi3ExitInitializationMode)(fmi3Instance instance)
{
    return status3(fmi2ExitInitializationMode(instance));
}

FMI3_FUNCTION(fmi3Status, fmi3EnterEventMode)(fmi3Instance instance) { return status3(fmi2EnterEventMode(instance)); }

FMI3_FUNCTION(fmi3Status, fmi3Terminate)(fmi3Instance instance) { return status3(fmi2Terminate(instance)); }

FMI3_FUNCTION(fmi3Status, fmi3Reset)(fmi3Instance instance) { return status3(fmi2Reset(instance)); }

/* ---- getters and setters ----------------------------------------------------------------------------- */

FMI3_FUNCTION(fmi3Status, fmi3GetFloat64)(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                          size_t nValueReferences, fmi3Float64 values[], size_t nValues)
{
    INSTANCE;
    /* the independent variable time, anywhere among the value references (fmusim asks for it with the others):
     * the others got first, then the values put in place */
    size_t ntime = 0;
    for (size_t i = 0; valueReferences != NULL && i < nValueReferences; ++i)
        ntime += valueReferences[i] == FMI3_TIME_VR;
    if (ntime > 0) {
        if (values == NULL || nValues < ntime || (ntime == nValueReferences && nValues != ntime))
            return (fmi3Status)instance_fail(inst, "fmi3GetFloat64: the %lu value references "
                                             "(time among them) do not hold nValues = %lu values", (unsigned long)nValueReferences,
                                             (unsigned long)nValues);
        size_t nrest = nValueReferences - ntime, nvals = nValues - ntime;
        fmi3ValueReference *rest = (fmi3ValueReference *)malloc((nrest > 0 ? nrest : 1) * sizeof *rest);
        fmi3Float64 *got = (fmi3Float64 *)malloc((nvals > 0 ? nvals : 1) * sizeof *got);
        fmi3Status st = fmi3Error;
        if (rest == NULL || got == NULL) {
            instance_fail(inst, "fmi3GetFloat64: out of memory");
        } else {
            size_t r = 0;
            for (size_t i = 0; i < nValueReferences; ++i)
                if (valueReferences[i] != FMI3_TIME_VR)
                    rest[r++] = valueReferences[i];
            st = nrest > 0 ? FMI3_NAME(fmi3GetFloat64)(instance, rest, nrest, got, nvals) : fmi3OK;
            if (st <= fmi3Warning) {
                size_t k = 0, g = 0;
                for (size_t i = 0; i < nValueReferences; ++i) {
                    if (valueReferences[i] == FMI3_TIME_VR) {
                        values[k++] = inst->time;
                    } else {
                        for (int j = 0; j < FMI3_SIZE[valueReferences[i]]; ++j)
                            values[k++] = got[g++];
                    }
                }
            }
        }
        free(rest);
        free(got);
        return st;
    }
    fmi2ValueReference *vrs;
    size_t n;
    if (expand(inst, "fmi3GetFloat64", valueReferences, nValueReferences, nValues, &vrs, &n) != fmi3OK)
        return fmi3Error;
    fmi2Status s = fmi2GetReal(instance, vrs, n, values);
    free(vrs);
    return status3(s);
}

/* fmi3<fmi3_name> over fmi2<fmi2_name> for values of the same C type (arrays expanded) */
#define FORWARD_VALUES(fmi3_name, fmi2_name, T3, CONST)                                                      \
    FMI3_FUNCTION(fmi3Status, fmi3_name)(fmi3Instance instance, const fmi3ValueReference valueReferences[],  \
                                        size_t nValueReferences, CONST T3 values[], size_t nValues)          \
    {                                                                                                        \
        INSTANCE;                                                                                            \
        fmi2ValueReference *vrs;                                                                             \
        size_t n;                                                                                            \
        if (expand(inst, #fmi3_name, valueReferences, nValueReferences, nValues, &vrs, &n) != fmi3OK)        \
            return fmi3Error;                                                                                \
        fmi2Status s = fmi2_name(instance, vrs, n, values);                                                  \
        free(vrs);                                                                                           \
        return status3(s);                                                                                   \
    }
#define NOTHING
FORWARD_VALUES(fmi3SetFloat64, fmi2SetReal, fmi3Float64, const)
FORWARD_VALUES(fmi3GetString, fmi2GetString, fmi3String, NOTHING)
FORWARD_VALUES(fmi3SetString, fmi2SetString, fmi3String, const)

FMI3_FUNCTION(fmi3Status, fmi3GetBoolean)(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                          size_t nValueReferences, fmi3Boolean values[], size_t nValues)
{
    INSTANCE;
    fmi2ValueReference *vrs;
    size_t n;
    if (expand(inst, "fmi3GetBoolean", valueReferences, nValueReferences, nValues, &vrs, &n) != fmi3OK)
        return fmi3Error;
    fmi2Status s = fmi2OK;
    for (size_t i = 0; i < n && s == fmi2OK; ++i) {
        fmi2Boolean b = fmi2False;
        s = fmi2GetBoolean(instance, &vrs[i], 1, &b);
        values[i] = b ? fmi3True : fmi3False;
    }
    free(vrs);
    return status3(s);
}

FMI3_FUNCTION(fmi3Status, fmi3SetBoolean)(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                          size_t nValueReferences, const fmi3Boolean values[], size_t nValues)
{
    INSTANCE;
    fmi2ValueReference *vrs;
    size_t n;
    if (expand(inst, "fmi3SetBoolean", valueReferences, nValueReferences, nValues, &vrs, &n) != fmi3OK)
        return fmi3Error;
    fmi2Status s = fmi2OK;
    for (size_t i = 0; i < n && s == fmi2OK; ++i) {
        const fmi2Boolean b = values[i] ? fmi2True : fmi2False;
        s = fmi2SetBoolean(instance, &vrs[i], 1, &b);
    }
    free(vrs);
    return status3(s);
}

/* Types this FMU has no variable of: fmi3OK for nothing, else an error naming the value reference. */
static fmi3Status no_variables(fmi3Instance instance, const char *function, const fmi3ValueReference vrs[],
                               size_t nvr)
{
    INSTANCE;
    if (nvr == 0)
        return fmi3OK;
    return (fmi3Status)instance_fail(inst, "%s: this FMU has no variable of this type (value reference %u)", function,
                                     vrs != NULL ? (unsigned)vrs[0] : 0u);
}

#define NO_VARIABLES_OF(T)                                                                                      \
    FMI3_FUNCTION(fmi3Status, fmi3Get##T)(fmi3Instance instance, const fmi3ValueReference valueReferences[],   \
                                          size_t nValueReferences, fmi3##T values[], size_t nValues)           \
    {                                                                                                           \
        (void)values;                                                                                           \
        (void)nValues;                                                                                          \
        return no_variables(instance, "fmi3Get" #T, valueReferences, nValueReferences);                         \
    }                                                                                                           \
    FMI3_FUNCTION(fmi3Status, fmi3Set##T)(fmi3Instance instance, const fmi3ValueReference valueReferences[],   \
                                          size_t nValueReferences, const fmi3##T values[], size_t nValues)     \
    {                                                                                                           \
        (void)values;                                                                                           \
        (void)nValues;                                                                                          \
        return no_variables(instance, "fmi3Set" #T, valueReferences, nValueReferences);                         \
    }
NO_VARIABLES_OF(Float32)
NO_VARIABLES_OF(Int8)
NO_VARIABLES_OF(UInt8)
NO_VARIABLES_OF(Int16)
NO_VARIABLES_OF(UInt16)
NO_VARIABLES_OF(Int32)
NO_VARIABLES_OF(UInt32)
NO_VARIABLES_OF(Int64)
NO_VARIABLES_OF(UInt64)

FMI3_FUNCTION(fmi3Status, fmi3GetBinary)(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                         size_t nValueReferences, size_t valueSizes[], fmi3Binary values[],
                                         size_t nValues)
{
    (void)valueSizes;
    (void)values;
    (void)nValues;
    return no_variables(instance, "fmi3GetBinary", valueReferences, nValueReferences);
}

FMI3_FUNCTION(fmi3Status, fmi3SetBinary)(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                         size_t nValueReferences, const size_t valueSizes[],
                                         const fmi3Binary values[], size_t nValues)
{
    (void)valueSizes;
    (void)values;
    (void)nValues;
    return no_variables(instance, "fmi3SetBinary", valueReferences, nValueReferences);
}

FMI3_FUNCTION(fmi3Status, fmi3GetClock)(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                        size_t nValueReferences, fmi3Clock values[])
{
    (void)values;
    return no_variables(instance, "fmi3GetClock", valueReferences, nValueReferences);
}

FMI3_FUNCTION(fmi3Status, fmi3SetClock)(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                        size_t nValueReferences, const fmi3Clock values[])
{
    (void)values;
    return no_variables(instance, "fmi3SetClock", valueReferences, nValueReferences);
}

/* ---- what these FMUs do not do -------------------------------------------------------------------------- */

#define REFUSE(function, reason)                                                                     \
    INSTANCE;                                                                                       \
    return (fmi3Status)instance_fail(inst, function ": not supported by this FMU (" reason ")")

FMI3_FUNCTION(fmi3Status, fmi3GetNumberOfVariableDependencies)(fmi3Instance instance,
                                                               fmi3ValueReference valueReference,
                                                               size_t *nDependencies)
{
    (void)valueReference;
    (void)nDependencies;
    REFUSE("fmi3GetNumberOfVariableDependencies", "the dependencies are the modelDescription's ModelStructure");
}

FMI3_FUNCTION(fmi3Status, fmi3GetVariableDependencies)(fmi3Instance instance, fmi3ValueReference dependent,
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
    REFUSE("fmi3GetVariableDependencies", "the dependencies are the modelDescription's ModelStructure");
}

FMI3_FUNCTION(fmi3Status, fmi3GetAdjointDerivative)(fmi3Instance instance, const fmi3ValueReference unknowns[],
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
    REFUSE("fmi3GetAdjointDerivative", "providesAdjointDerivatives=\"false\"");
}

FMI3_FUNCTION(fmi3Status, fmi3EnterConfigurationMode)(fmi3Instance instance)
{
    REFUSE("fmi3EnterConfigurationMode", "no structural parameters");
}

FMI3_FUNCTION(fmi3Status, fmi3ExitConfigurationMode)(fmi3Instance instance)
{
    REFUSE("fmi3ExitConfigurationMode", "no structural parameters");
}

/* A clock function, refused (these FMUs have no clocks): fmi3Status name(instance, valueReferences,
 * nValueReferences, <params>); <unused>: a (void) cast of each parameter of <params>. */
#define IPOC_PARAMS(...) __VA_ARGS__
#define NO_CLOCKS(name, params, unused)                                                                      \
    FMI3_FUNCTION(fmi3Status, name)(fmi3Instance instance, const fmi3ValueReference vrs[], size_t n,          \
                                    IPOC_PARAMS params)                                                        \
    {                                                                                                          \
        (void)vrs, (void)n;                                                                                    \
        unused                                                                                                 \
        REFUSE(#name, "no clocks");                                                                            \
    }

NO_CLOCKS(fmi3GetIntervalDecimal, (fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]),
          (void)intervals; (void)qualifiers;)
NO_CLOCKS(fmi3GetIntervalFraction,
          (fmi3UInt64 counters[], fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[]),
          (void)counters; (void)resolutions; (void)qualifiers;)
NO_CLOCKS(fmi3GetShiftDecimal, (fmi3Float64 shifts[]), (void)shifts;)
NO_CLOCKS(fmi3GetShiftFraction, (fmi3UInt64 counters[], fmi3UInt64 resolutions[]), (void)counters; (void)resolutions;)
NO_CLOCKS(fmi3SetIntervalDecimal, (const fmi3Float64 intervals[]), (void)intervals;)
NO_CLOCKS(fmi3SetIntervalFraction, (const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]),
          (void)counters; (void)resolutions;)
NO_CLOCKS(fmi3SetShiftDecimal, (const fmi3Float64 shifts[]), (void)shifts;)
NO_CLOCKS(fmi3SetShiftFraction, (const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]),
          (void)counters; (void)resolutions;)

FMI3_FUNCTION(fmi3Status, fmi3ActivateModelPartition)(fmi3Instance instance, fmi3ValueReference clockReference,
                                                      fmi3Float64 activationTime)
{
    (void)clockReference;
    (void)activationTime;
    REFUSE("fmi3ActivateModelPartition", "not a Scheduled Execution FMU");
}

FMI3_FUNCTION(fmi3Status, fmi3GetOutputDerivatives)(fmi3Instance instance, const fmi3ValueReference vrs[],
                                                    size_t nValueReferences, const fmi3Int32 orders[],
                                                    fmi3Float64 values[], size_t nValues)
{
    (void)vrs, (void)nValueReferences, (void)orders, (void)values, (void)nValues;
    REFUSE("fmi3GetOutputDerivatives", "maxOutputDerivativeOrder=\"0\"");
}

/* ---- FMU state and directional derivatives: the FMI 2.0 layer's ----------------------------------------- */

FMI3_FUNCTION(fmi3Status, fmi3GetFMUState)(fmi3Instance instance, fmi3FMUState *FMUState)
{
    return status3(fmi2GetFMUstate(instance, FMUState));
}

FMI3_FUNCTION(fmi3Status, fmi3SetFMUState)(fmi3Instance instance, fmi3FMUState FMUState)
{
    return status3(fmi2SetFMUstate(instance, FMUState));
}

FMI3_FUNCTION(fmi3Status, fmi3FreeFMUState)(fmi3Instance instance, fmi3FMUState *FMUState)
{
    return status3(fmi2FreeFMUstate(instance, FMUState));
}

FMI3_FUNCTION(fmi3Status, fmi3SerializedFMUStateSize)(fmi3Instance instance, fmi3FMUState FMUState, size_t *size)
{
    return status3(fmi2SerializedFMUstateSize(instance, FMUState, size));
}

FMI3_FUNCTION(fmi3Status, fmi3SerializeFMUState)(fmi3Instance instance, fmi3FMUState FMUState,
                                                 fmi3Byte serializedState[], size_t size)
{
    return status3(fmi2SerializeFMUstate(instance, FMUState, (fmi2Byte *)serializedState, size));
}

FMI3_FUNCTION(fmi3Status, fmi3DeserializeFMUState)(fmi3Instance instance, const fmi3Byte serializedState[],
                                                   size_t size, fmi3FMUState *FMUState)
{
    return status3(fmi2DeSerializeFMUstate(instance, (const fmi2Byte *)serializedState, size, FMUState));
}

/* sensitivity = J seed over the unknowns' and knowns' values (arrays expanded; providesDirectionalDerivatives). */
FMI3_FUNCTION(fmi3Status, fmi3GetDirectionalDerivative)(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                                        size_t nUnknowns, const fmi3ValueReference knowns[],
                                                        size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                                        fmi3Float64 sensitivity[], size_t nSensitivity)
{
    INSTANCE;
    fmi2ValueReference *u, *k;
    size_t nu, nk;
    if (expand(inst, "fmi3GetDirectionalDerivative", unknowns, nUnknowns, nSensitivity, &u, &nu) != fmi3OK)
        return fmi3Error;
    if (expand(inst, "fmi3GetDirectionalDerivative", knowns, nKnowns, nSeed, &k, &nk) != fmi3OK) {
        free(u);
        return fmi3Error;
    }
    fmi2Status s = fmi2GetDirectionalDerivative(instance, u, nu, k, nk, seed, sensitivity);
    free(u);
    free(k);
    return status3(s);
}

/* ---- events (none), Model Exchange, Co-Simulation -------------------------------------------------------- */

FMI3_FUNCTION(fmi3Status, fmi3EvaluateDiscreteStates)(fmi3Instance instance)
{
    INSTANCE;
    return (fmi3Status)allowed(inst, "fmi3EvaluateDiscreteStates", ST_EVENT | ST_CONTINUOUS_TIME | ST_STEP_COMPLETE);
}

FMI3_FUNCTION(fmi3Status, fmi3UpdateDiscreteStates)(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                                    fmi3Boolean *terminateSimulation,
                                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                                    fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime)
{
    fmi2EventInfo info;
    fmi2Status s = fmi2NewDiscreteStates(instance, &info);
    if (s != fmi2OK)
        return status3(s);
    /* each output may be NULL (FMI 3.0) */
    if (discreteStatesNeedUpdate != NULL)
        *discreteStatesNeedUpdate = info.newDiscreteStatesNeeded != fmi2False;
    if (terminateSimulation != NULL)
        *terminateSimulation = info.terminateSimulation != fmi2False;
    if (nominalsOfContinuousStatesChanged != NULL)
        *nominalsOfContinuousStatesChanged = info.nominalsOfContinuousStatesChanged != fmi2False;
    if (valuesOfContinuousStatesChanged != NULL)
        *valuesOfContinuousStatesChanged = info.valuesOfContinuousStatesChanged != fmi2False;
    if (nextEventTimeDefined != NULL)
        *nextEventTimeDefined = info.nextEventTimeDefined != fmi2False;
    if (nextEventTime != NULL)
        *nextEventTime = info.nextEventTime;
    return fmi3OK;
}

FMI3_FUNCTION(fmi3Status, fmi3EnterContinuousTimeMode)(fmi3Instance instance)
{
    return status3(fmi2EnterContinuousTimeMode(instance));
}

FMI3_FUNCTION(fmi3Status, fmi3CompletedIntegratorStep)(fmi3Instance instance,
                                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation)
{
    fmi2Boolean enter = fmi2False, stop = fmi2False;
    fmi2Status s = fmi2CompletedIntegratorStep(instance, noSetFMUStatePriorToCurrentPoint ? fmi2True : fmi2False,
                                               &enter, &stop);
    if (s == fmi2OK && enterEventMode != NULL)
        *enterEventMode = enter != fmi2False;
    if (s == fmi2OK && terminateSimulation != NULL)
        *terminateSimulation = stop != fmi2False;
    return status3(s);
}

FMI3_FUNCTION(fmi3Status, fmi3SetTime)(fmi3Instance instance, fmi3Float64 time)
{
    return status3(fmi2SetTime(instance, time));
}

FMI3_FUNCTION(fmi3Status, fmi3SetContinuousStates)(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                                   size_t nContinuousStates)
{
    return status3(fmi2SetContinuousStates(instance, continuousStates, nContinuousStates));
}

FMI3_FUNCTION(fmi3Status, fmi3GetContinuousStateDerivatives)(fmi3Instance instance, fmi3Float64 derivatives[],
                                                             size_t nContinuousStates)
{
    return status3(fmi2GetDerivatives(instance, derivatives, nContinuousStates));
}

FMI3_FUNCTION(fmi3Status, fmi3GetEventIndicators)(fmi3Instance instance, fmi3Float64 eventIndicators[],
                                                  size_t nEventIndicators)
{
    return status3(fmi2GetEventIndicators(instance, eventIndicators, nEventIndicators));
}

FMI3_FUNCTION(fmi3Status, fmi3GetContinuousStates)(fmi3Instance instance, fmi3Float64 continuousStates[],
                                                   size_t nContinuousStates)
{
    return status3(fmi2GetContinuousStates(instance, continuousStates, nContinuousStates));
}

FMI3_FUNCTION(fmi3Status, fmi3GetNominalsOfContinuousStates)(fmi3Instance instance, fmi3Float64 nominals[],
                                                             size_t nContinuousStates)
{
    return status3(fmi2GetNominalsOfContinuousStates(instance, nominals, nContinuousStates));
}

FMI3_FUNCTION(fmi3Status, fmi3GetNumberOfEventIndicators)(fmi3Instance instance, size_t *nEventIndicators)
{
    INSTANCE;
    if (nEventIndicators == NULL)
        return (fmi3Status)instance_fail(inst, "fmi3GetNumberOfEventIndicators: nEventIndicators must not be NULL");
    *nEventIndicators = 0;
    return fmi3OK;
}

FMI3_FUNCTION(fmi3Status, fmi3GetNumberOfContinuousStates)(fmi3Instance instance, size_t *nContinuousStates)
{
    INSTANCE;
    if (nContinuousStates == NULL)
        return (fmi3Status)instance_fail(inst, "fmi3GetNumberOfContinuousStates: nContinuousStates must not be NULL");
    *nContinuousStates = (size_t)N_STATES;
    return fmi3OK;
}

/* Co-Simulation without event mode is always in step mode after initialization. */
FMI3_FUNCTION(fmi3Status, fmi3EnterStepMode)(fmi3Instance instance)
{
    INSTANCE;
    if (allowed(inst, "fmi3EnterStepMode", ST_STEP_COMPLETE) != fmi2OK)
        return fmi3Error;
    return inst->type == fmi2CoSimulation ? fmi3OK
                                          : (fmi3Status)instance_fail(inst, "fmi3EnterStepMode: the instance was "
                                                                      "created for Model Exchange");
}

FMI3_FUNCTION(fmi3Status, fmi3DoStep)(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    INSTANCE;
    if (eventHandlingNeeded == NULL || terminateSimulation == NULL || earlyReturn == NULL
        || lastSuccessfulTime == NULL)
        return (fmi3Status)instance_fail(inst, "fmi3DoStep: eventHandlingNeeded, terminateSimulation, earlyReturn "
                                         "and lastSuccessfulTime must not be NULL");
    fmi2Status s = fmi2DoStep(instance, currentCommunicationPoint, communicationStepSize,
                              noSetFMUStatePriorToCurrentPoint ? fmi2True : fmi2False);
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    *lastSuccessfulTime = inst->time;
    return status3(s);
}
