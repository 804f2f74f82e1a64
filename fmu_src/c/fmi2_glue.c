/*
 * The FMI 2.0 layer shared by every native ipoc_cosim FMU (Co-Simulation and Model Exchange), written once.
 *
 * It owns the instance (its own malloc/free: canNotUseMemoryManagementFunctions="true"), the FMI state machine, the
 * checks the variable table of config.h implies (type, causality, variability, finite values, fixed
 * parameters frozen after initialization), strings, and the Model Exchange state vector (the table's
 * STATE_VRS / DERIVATIVE_VRS). The physics comes from model.c through model.h.
 *
 * Errors: every failed call logs its reason through the logger callback with status fmi2Error (whatever
 * loggingOn says), puts the instance in an error state in which only getters, fmi2Reset and fmi2FreeInstance
 * are accepted, and returns fmi2Error. Unsupported functions (input and output derivatives, fmi2CancelStep)
 * do the same. No call aborts the process.
 *
 * Logging: the categories of config.h (LOG_<name>, declared in the modelDescription); fmi2SetDebugLogging
 * switches them (an unknown name is an error); debug messages (mode changes, parameters set, each step) appear
 * only when switched on. FMU state: get/set/free and serialize/deserialize a copy of the instance's values and
 * mode (canGetAndSetFMUstate, canSerializeFMUstate). Directional derivatives: from the model's analytic
 * partial derivatives (model_partial).
 */
#include "fp_strict.h" /* no FMA contraction here either: the time check and the directional derivatives' sums */

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "model.h"

static const VariableInfo VARIABLES[N_VARIABLES] = {VARIABLE_TABLE};
#if N_STATES > 0
static const fmi2ValueReference STATE_VRS[N_STATES] = {STATE_VR_LIST};
static const fmi2ValueReference DERIVATIVE_VRS[N_STATES] = {DERIVATIVE_VR_LIST};
#endif

/* Relative distance (to max(1, |t|)) within which fmi2DoStep's currentCommunicationPoint is where the FMU is. */
#define TIME_TOLERANCE 1e-9

#define ANY_STATE (ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP_COMPLETE | ST_EVENT | ST_CONTINUOUS_TIME \
                   | ST_TERMINATED | ST_ERROR)
#define GET_STATES (ST_INITIALIZATION | ST_STEP_COMPLETE | ST_EVENT | ST_CONTINUOUS_TIME | ST_TERMINATED \
                    | ST_ERROR)
#define SET_STATES (ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP_COMPLETE | ST_EVENT | ST_CONTINUOUS_TIME)

/* ---- instance helpers ------------------------------------------------------------------------------ */

/* printf-format the variadic arguments after <format>, the calling function's last named parameter, into the
 * char array <buffer> (cut to its size) */
#define FORMAT_VARARGS(buffer, format)                                                                     \
    do {                                                                                                   \
        va_list args_;                                                                                     \
        va_start(args_, format);                                                                           \
        vsnprintf(buffer, sizeof buffer, format, args_);                                                   \
        va_end(args_);                                                                                     \
    } while (0)

static void log_message(Instance *inst, fmi2Status status, const char *category, const char *text)
{
    if (inst->callbacks.logger != NULL)
        inst->callbacks.logger(inst->callbacks.componentEnvironment, inst->instance_name, status, category,
                               "%s", text);
}

fmi2Status instance_fail(Instance *inst, const char *format, ...)
{
    FORMAT_VARARGS(inst->message, format);
    log_message(inst, fmi2Error, "logStatusError", inst->message);
    inst->state = ST_ERROR;
    return fmi2Error;
}

int instance_initializing(const Instance *inst)
{
    return (inst->state & (ST_INSTANTIATED | ST_INITIALIZATION)) != 0;
}

static const char *const LOG_NAMES[N_LOG_CATEGORIES] = {LOG_CATEGORY_NAMES};
#define ALL_CATEGORIES ((1u << N_LOG_CATEGORIES) - 1u)

int instance_logs(const Instance *inst, int category)
{
    return inst->logging_on && (inst->log_mask & ((1u << category) | (1u << LOG_logAll))) != 0;
}

void instance_log(Instance *inst, int category, const char *format, ...)
{
    if (!instance_logs(inst, category))
        return;
    char text[1024];
    FORMAT_VARARGS(text, format);
    log_message(inst, fmi2OK, LOG_NAMES[category], text);
}

static const char *state_name(InstanceState state)
{
    switch (state) {
    case ST_INSTANTIATED: return "instantiated";
    case ST_INITIALIZATION: return "initialization mode";
    case ST_STEP_COMPLETE: return "step complete";
    case ST_EVENT: return "event mode";
    case ST_CONTINUOUS_TIME: return "continuous-time mode";
    case ST_TERMINATED: return "terminated";
    default: return "error (after an earlier fmi2Error; only fmi2Reset or fmi2FreeInstance help)";
    }
}

/* fmi2OK if the call is allowed in the instance's state, else fails naming the call and the state. */
static fmi2Status allowed(Instance *inst, const char *function, unsigned states)
{
    if (inst->state & states)
        return fmi2OK;
    if (inst->state == ST_ERROR) {
        /* already in error: report, stay there */
        snprintf(inst->message, sizeof inst->message, "%s: not allowed in state %s", function,
                 state_name(inst->state));
        log_message(inst, fmi2Error, "logStatusError", inst->message);
        return fmi2Error;
    }
    return instance_fail(inst, "%s: not allowed in state %s", function, state_name(inst->state));
}

#define BEGIN(function, states)                                         \
    Instance *inst = (Instance *)c;                                     \
    if (inst == NULL)                                                   \
        return fmi2Error;                                               \
    if (allowed(inst, function, (states)) != fmi2OK)                    \
        return fmi2Error

static char *copy_string(const char *text)
{
    size_t n = strlen(text) + 1;
    char *p = (char *)malloc(n);
    if (p != NULL)
        memcpy(p, text, n);
    return p;
}

static void free_strings(Instance *inst)
{
    for (int i = 0; i < N_STRINGS; ++i) {
        if (inst->s[i] != NULL)
            free(inst->s[i]);
        inst->s[i] = NULL;
    }
}

/* Load the table's start values (the baked-in parameters) and reset the model; 0 if out of memory. */
static int load_start_values(Instance *inst)
{
    int ok = 1;
    free_strings(inst);
    for (int i = 0; i < N_REALS; ++i)
        inst->r[i] = VARIABLES[i].real_start;
#if N_BOOLEANS > 0
    for (int i = 0; i < N_BOOLEANS; ++i)
        inst->b[i] = VARIABLES[N_REALS + i].boolean_start ? fmi2True : fmi2False;
#endif
#if N_STRINGS > 0
    for (int i = 0; i < N_STRINGS; ++i)
        if ((inst->s[i] = copy_string(VARIABLES[N_REALS + N_BOOLEANS + i].string_start)) == NULL)
            ok = 0;
#endif
    inst->time = 0.0;
    inst->stale = ~0u;
    model_reset(inst);
    return ok;
}

static const char *type_name(int type)
{
    return type == TYPE_REAL ? "Real" : type == TYPE_BOOLEAN ? "Boolean" : "String";
}

/* The table entry of vr if it is a variable of the given type, else fails (NULL). */
static const VariableInfo *lookup(Instance *inst, const char *function, fmi2ValueReference vr, int type)
{
    if (vr < (fmi2ValueReference)N_VARIABLES && VARIABLES[vr].type == type)
        return &VARIABLES[vr];
    if (vr < (fmi2ValueReference)N_VARIABLES)
        instance_fail(inst, "%s: value reference %u is %s, a %s variable", function, (unsigned)vr,
                      VARIABLES[vr].name, type_name(VARIABLES[vr].type));
    else
        instance_fail(inst, "%s: no %s variable with value reference %u (this FMU has %d variables)", function,
                      type_name(type), (unsigned)vr, N_VARIABLES);
    return NULL;
}

/* Whether the variable may be set now; fails otherwise. *unchanged_only: a fixed parameter after
 * initialization, which may only be "set" to its current value. */
static fmi2Status settable(Instance *inst, const char *function, const VariableInfo *v, int *unchanged_only)
{
    *unchanged_only = 0;
    if (v->causality == CAUSALITY_INPUT) {
        return fmi2OK;
    }
    if (v->causality != CAUSALITY_PARAMETER || v->variability == VARIABILITY_CONSTANT) {
        const char *what = v->variability == VARIABILITY_CONSTANT ? "a constant"
                           : v->causality == CAUSALITY_OUTPUT ? "an output"
                           : v->causality == CAUSALITY_LOCAL ? "a computed local variable"
                                                              : "not settable";
        return instance_fail(inst, "%s: %s is %s and cannot be set", function, v->name, what);
    }
    if (inst->state == ST_CONTINUOUS_TIME)
        return instance_fail(inst, "%s: parameter %s cannot be set in continuous-time mode (only inputs and "
                             "continuous states)", function, v->name);
    if (v->variability == VARIABILITY_FIXED && !instance_initializing(inst))
        *unchanged_only = 1;
    return fmi2OK;
}

#define FIXED_MESSAGE "%s: %s is a fixed parameter: it can only be changed before exitInitializationMode"

/* ---- FMI functions: instance life cycle -------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    (void)fmuResourceLocation;
    (void)visible;
    if (functions == NULL)
        return NULL;
    fmi2CallbackFunctions cb = *functions;
    const char *name = instanceName != NULL ? instanceName : MODEL_IDENTIFIER_STRING;
    if (fmuType != fmi2CoSimulation && fmuType != fmi2ModelExchange) {
        if (cb.logger != NULL)
            cb.logger(cb.componentEnvironment, name, fmi2Error, "logStatusError",
                      "fmi2Instantiate: unknown fmuType %d (fmi2ModelExchange = 0 or fmi2CoSimulation = 1)",
                      (int)fmuType);
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, MODEL_GUID) != 0) {
        if (cb.logger != NULL)
            cb.logger(cb.componentEnvironment, name, fmi2Error, "logStatusError",
                      "fmi2Instantiate: GUID %s does not match this binary's %s (the modelDescription.xml of "
                      "another build?)", fmuGUID != NULL ? fmuGUID : "(null)", MODEL_GUID);
        return NULL;
    }
    Instance *inst = (Instance *)calloc(1, sizeof(Instance));
    if (inst == NULL)
        return NULL;
    inst->callbacks = cb;
    inst->type = fmuType;
    inst->logging_on = loggingOn ? 1 : 0;
    /* loggingOn: every category but logAll (one message per step or output read), which fmi2SetDebugLogging
     * switches on, as Reference-FMUs log events only after fmi2Instantiate(loggingOn) */
    inst->log_mask = ALL_CATEGORIES & ~(1u << LOG_logAll);
    inst->state = ST_INSTANTIATED;
    inst->instance_name = copy_string(name);
    if (inst->instance_name == NULL || !load_start_values(inst)) {
        if (cb.logger != NULL)
            cb.logger(cb.componentEnvironment, name, fmi2Error, "logStatusError", "fmi2Instantiate: out of memory");
        free_strings(inst);
        free(inst->instance_name);
        free(inst);
        return NULL;
    }
    return inst;
}

void fmi2FreeInstance(fmi2Component c)
{
    Instance *inst = (Instance *)c;
    if (inst == NULL)
        return;
    free_strings(inst);
    free(inst->instance_name);
    free(inst);
}

/* nCategories = 0: every category on (loggingOn) or off; else the named ones, each one of the modelDescription's
 * LogCategories (an unknown name is an error, and nothing changes). */
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    BEGIN("fmi2SetDebugLogging", ANY_STATE);
    if (nCategories > 0 && categories == NULL)
        return instance_fail(inst, "fmi2SetDebugLogging: categories must not be NULL");
    unsigned mask = 0;
    for (size_t i = 0; i < nCategories; ++i) {
        int k = 0;
        while (k < N_LOG_CATEGORIES && (categories[i] == NULL || strcmp(categories[i], LOG_NAMES[k]) != 0))
            ++k;
        if (k == N_LOG_CATEGORIES)
            return instance_fail(inst, "fmi2SetDebugLogging: unknown log category \"%.100s\" (this FMU's are %s)",
                                 categories[i] != NULL ? categories[i] : "(null)", LOG_CATEGORY_LIST);
        mask |= 1u << k;
    }
    if (nCategories == 0) {
        inst->logging_on = loggingOn ? 1 : 0;
        inst->log_mask = ALL_CATEGORIES;
    } else if (loggingOn) {
        inst->log_mask = (inst->logging_on ? inst->log_mask : 0u) | mask;
        inst->logging_on = 1;
    } else {
        inst->log_mask &= ~mask;
    }
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    (void)toleranceDefined;
    (void)tolerance;
    BEGIN("fmi2SetupExperiment", ST_INSTANTIATED);
    if (!isfinite(startTime))
        return instance_fail(inst, "fmi2SetupExperiment: startTime must be finite, got %.17g", startTime);
    if (stopTimeDefined && !(stopTime >= startTime))
        return instance_fail(inst, "fmi2SetupExperiment: stopTime %.17g is before startTime %.17g", stopTime,
                             startTime);
    inst->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    BEGIN("fmi2EnterInitializationMode", ST_INSTANTIATED);
    inst->state = ST_INITIALIZATION;
    instance_log(inst, LOG_logEvents, "fmi2EnterInitializationMode: initialization mode at t = %.17g s",
                 inst->time);
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    BEGIN("fmi2ExitInitializationMode", ST_INITIALIZATION);
    if (model_exit_initialization(inst) != fmi2OK)
        return fmi2Error;
    inst->state = inst->type == fmi2ModelExchange ? ST_EVENT : ST_STEP_COMPLETE;
    instance_log(inst, LOG_logEvents, "fmi2ExitInitializationMode: %s at t = %.17g s", state_name(inst->state),
                 inst->time);
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    BEGIN("fmi2Terminate", ST_STEP_COMPLETE | ST_EVENT | ST_CONTINUOUS_TIME);
    inst->state = ST_TERMINATED;
    instance_log(inst, LOG_logEvents, "fmi2Terminate: terminated at t = %.17g s", inst->time);
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    BEGIN("fmi2Reset", ANY_STATE);
    inst->state = ST_INSTANTIATED;
    if (!load_start_values(inst))
        return instance_fail(inst, "fmi2Reset: out of memory");
    instance_log(inst, LOG_logEvents, "fmi2Reset: start values loaded, instantiated");
    return fmi2OK;
}

/* ---- FMI functions: getters and setters ------------------------------------------------------------------ */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    BEGIN("fmi2GetReal", GET_STATES);
    if (nvr > 0 && (vr == NULL || value == NULL))
        return instance_fail(inst, "fmi2GetReal: vr and value must not be NULL");
    for (size_t i = 0; i < nvr; ++i) {
        if (lookup(inst, "fmi2GetReal", vr[i], TYPE_REAL) == NULL)
            return fmi2Error;
        if (model_update(inst, vr[i]) != fmi2OK)
            return fmi2Error;
        value[i] = inst->r[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    BEGIN("fmi2SetReal", SET_STATES);
    if (nvr > 0 && (vr == NULL || value == NULL))
        return instance_fail(inst, "fmi2SetReal: vr and value must not be NULL");
    for (size_t i = 0; i < nvr; ++i) {
        const VariableInfo *v = lookup(inst, "fmi2SetReal", vr[i], TYPE_REAL);
        int unchanged_only;
        if (v == NULL || settable(inst, "fmi2SetReal", v, &unchanged_only) != fmi2OK)
            return fmi2Error;
        double x = value[i];
        inst->stale = ~0u;
        if (!isfinite(x))
            return instance_fail(inst, "fmi2SetReal: %s %s must be finite, got %.17g",
                                 v->causality == CAUSALITY_INPUT ? "input" : "parameter", v->name, x);
        if (model_check_real(inst, vr[i], x) != fmi2OK)
            return fmi2Error;
        if (unchanged_only) {
            if (x != inst->r[vr[i]])
                return instance_fail(inst, FIXED_MESSAGE, "fmi2SetReal", v->name);
            continue;
        }
        inst->r[vr[i]] = x;
        if (v->causality == CAUSALITY_PARAMETER)
            instance_log(inst, LOG_logAll, "fmi2SetReal: parameter %s = %.17g", v->name, x);
        if (model_real_changed(inst, vr[i]) != fmi2OK)
            return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    (void)value;
    BEGIN("fmi2GetInteger", GET_STATES);
    if (nvr > 0)
        return instance_fail(inst, "fmi2GetInteger: this FMU has no Integer variables (value reference %u)",
                             vr != NULL ? (unsigned)vr[0] : 0u);
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{
    (void)value;
    BEGIN("fmi2SetInteger", SET_STATES);
    if (nvr > 0)
        return instance_fail(inst, "fmi2SetInteger: this FMU has no Integer variables (value reference %u)",
                             vr != NULL ? (unsigned)vr[0] : 0u);
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    BEGIN("fmi2GetBoolean", GET_STATES);
    if (nvr > 0 && (vr == NULL || value == NULL))
        return instance_fail(inst, "fmi2GetBoolean: vr and value must not be NULL");
    for (size_t i = 0; i < nvr; ++i) {
        if (lookup(inst, "fmi2GetBoolean", vr[i], TYPE_BOOLEAN) == NULL)
            return fmi2Error;
        if (model_update(inst, vr[i]) != fmi2OK)
            return fmi2Error;
        value[i] = inst->b[vr[i] - N_REALS];
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{
    BEGIN("fmi2SetBoolean", SET_STATES);
    if (nvr > 0 && (vr == NULL || value == NULL))
        return instance_fail(inst, "fmi2SetBoolean: vr and value must not be NULL");
    for (size_t i = 0; i < nvr; ++i) {
        const VariableInfo *v = lookup(inst, "fmi2SetBoolean", vr[i], TYPE_BOOLEAN);
        int unchanged_only;
        if (v == NULL || settable(inst, "fmi2SetBoolean", v, &unchanged_only) != fmi2OK)
            return fmi2Error;
        fmi2Boolean x = value[i] ? fmi2True : fmi2False;
        fmi2Boolean *slot = &inst->b[vr[i] - N_REALS];
        if (unchanged_only) {
            if (x != *slot)
                return instance_fail(inst, FIXED_MESSAGE, "fmi2SetBoolean", v->name);
            continue;
        }
        *slot = x;
        inst->stale = ~0u;
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    BEGIN("fmi2GetString", GET_STATES);
    if (nvr > 0 && (vr == NULL || value == NULL))
        return instance_fail(inst, "fmi2GetString: vr and value must not be NULL");
    for (size_t i = 0; i < nvr; ++i) {
        if (lookup(inst, "fmi2GetString", vr[i], TYPE_STRING) == NULL)
            return fmi2Error;
        value[i] = inst->s[vr[i] - N_REALS - N_BOOLEANS];
    }
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    BEGIN("fmi2SetString", SET_STATES);
    if (nvr > 0 && (vr == NULL || value == NULL))
        return instance_fail(inst, "fmi2SetString: vr and value must not be NULL");
    for (size_t i = 0; i < nvr; ++i) {
        const VariableInfo *v = lookup(inst, "fmi2SetString", vr[i], TYPE_STRING);
        int unchanged_only;
        if (v == NULL || settable(inst, "fmi2SetString", v, &unchanged_only) != fmi2OK)
            return fmi2Error;
        if (value[i] == NULL)
            return instance_fail(inst, "fmi2SetString: the value of %s must not be NULL", v->name);
        char **slot = &inst->s[vr[i] - N_REALS - N_BOOLEANS];
        if (unchanged_only) {
            if (strcmp(value[i], *slot) != 0)
                return instance_fail(inst, FIXED_MESSAGE " (got \"%.200s\")", "fmi2SetString", v->name, value[i]);
            continue;
        }
        char *copy = copy_string(value[i]);
        if (copy == NULL)
            return instance_fail(inst, "fmi2SetString: out of memory");
        free(*slot);
        *slot = copy;
    }
    return fmi2OK;
}

/* ---- unsupported: input interpolation, output derivatives, cancelling a step ------------------------------ */

#define UNSUPPORTED(function, reason)                                                 \
    Instance *inst = (Instance *)c;                                                   \
    if (inst == NULL)                                                                 \
        return fmi2Error;                                                             \
    return instance_fail(inst, "%s is not supported by this FMU (%s)", function, reason)

/* ---- FMU state: a copy of the instance's values and mode, in memory or as bytes ------------------------------ */

typedef struct {
    InstanceState state;
    double time;
    unsigned stale;
    double r[N_REAL_SLOTS];
    fmi2Boolean b[N_BOOLEAN_SLOTS];
    char *s[N_STRING_SLOTS];
} Snapshot;

/* where an FMU state may be taken or restored: not after an error (nothing worth keeping) */
#define STATE_STATES (ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP_COMPLETE | ST_EVENT | ST_CONTINUOUS_TIME \
                      | ST_TERMINATED)
/* serialized: the magic, this binary's GUID, then the snapshot's fields (this platform's byte order) */
static const char STATE_MAGIC[] = "ipoc_cosim FMU state 1";

static void free_snapshot(Snapshot *snap)
{
    for (int i = 0; i < N_STRINGS; ++i)
        free(snap->s[i]);
    free(snap);
}

/* copy values, mode and strings from inst into snap (whose old strings are freed); 0 if out of memory */
static int take_snapshot(Snapshot *snap, const Instance *inst)
{
    snap->state = inst->state;
    snap->time = inst->time;
    snap->stale = inst->stale;
    memcpy(snap->r, inst->r, sizeof snap->r);
    memcpy(snap->b, inst->b, sizeof snap->b);
    for (int i = 0; i < N_STRINGS; ++i) {
        char *copy = copy_string(inst->s[i]);
        if (copy == NULL)
            return 0;
        free(snap->s[i]);
        snap->s[i] = copy;
    }
    return 1;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    BEGIN("fmi2GetFMUstate", STATE_STATES);
    if (FMUstate == NULL)
        return instance_fail(inst, "fmi2GetFMUstate: FMUstate must not be NULL");
    Snapshot *snap = (Snapshot *)*FMUstate;
    int fresh = snap == NULL;
    if (fresh && (snap = (Snapshot *)calloc(1, sizeof(Snapshot))) == NULL)
        return instance_fail(inst, "fmi2GetFMUstate: out of memory");
    if (!take_snapshot(snap, inst)) {
        if (fresh)
            free_snapshot(snap);
        return instance_fail(inst, "fmi2GetFMUstate: out of memory");
    }
    *FMUstate = snap;
    instance_log(inst, LOG_logAll, "fmi2GetFMUstate: state at t = %.17g s saved", inst->time);
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    BEGIN("fmi2SetFMUstate", STATE_STATES);
    const Snapshot *snap = (const Snapshot *)FMUstate;
    if (snap == NULL)
        return instance_fail(inst, "fmi2SetFMUstate: FMUstate must not be NULL");
    char *copies[N_STRING_SLOTS] = {NULL};
    for (int i = 0; i < N_STRINGS; ++i)
        if ((copies[i] = copy_string(snap->s[i])) == NULL) {
            for (int j = 0; j < i; ++j)
                free(copies[j]);
            return instance_fail(inst, "fmi2SetFMUstate: out of memory");
        }
    free_strings(inst);
    for (int i = 0; i < N_STRINGS; ++i)
        inst->s[i] = copies[i];
    inst->state = snap->state;
    inst->time = snap->time;
    inst->stale = snap->stale;
    memcpy(inst->r, snap->r, sizeof snap->r);
    memcpy(inst->b, snap->b, sizeof snap->b);
    instance_log(inst, LOG_logAll, "fmi2SetFMUstate: state at t = %.17g s restored (%s)", inst->time,
                 state_name(inst->state));
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    BEGIN("fmi2FreeFMUstate", ANY_STATE);
    if (FMUstate == NULL)
        return instance_fail(inst, "fmi2FreeFMUstate: FMUstate must not be NULL");
    if (*FMUstate != NULL)
        free_snapshot((Snapshot *)*FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

static size_t serialized_size(const Snapshot *snap)
{
    size_t n = sizeof STATE_MAGIC + sizeof MODEL_GUID + sizeof(int) + sizeof(double) + sizeof(unsigned)
               + sizeof snap->r + sizeof snap->b;
    for (int i = 0; i < N_STRINGS; ++i)
        n += strlen(snap->s[i]) + 1;
    return n;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    BEGIN("fmi2SerializedFMUstateSize", ANY_STATE);
    if (FMUstate == NULL || size == NULL)
        return instance_fail(inst, "fmi2SerializedFMUstateSize: FMUstate and size must not be NULL");
    *size = serialized_size((const Snapshot *)FMUstate);
    return fmi2OK;
}

#define PUT(p, x) (memcpy((p), &(x), sizeof(x)), (p) += sizeof(x))
#define TAKE(x, p) (memcpy(&(x), (p), sizeof(x)), (p) += sizeof(x))

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size)
{
    BEGIN("fmi2SerializeFMUstate", ANY_STATE);
    const Snapshot *snap = (const Snapshot *)FMUstate;
    if (snap == NULL || serializedState == NULL)
        return instance_fail(inst, "fmi2SerializeFMUstate: FMUstate and serializedState must not be NULL");
    if (size != serialized_size(snap))
        return instance_fail(inst, "fmi2SerializeFMUstate: size is %lu bytes, the state needs %lu "
                             "(fmi2SerializedFMUstateSize)", (unsigned long)size,
                             (unsigned long)serialized_size(snap));
    char *p = (char *)serializedState;
    const int mode = (int)snap->state;
    memcpy(p, STATE_MAGIC, sizeof STATE_MAGIC);
    p += sizeof STATE_MAGIC;
    memcpy(p, MODEL_GUID, sizeof MODEL_GUID);
    p += sizeof MODEL_GUID;
    PUT(p, mode);
    PUT(p, snap->time);
    PUT(p, snap->stale);
    PUT(p, snap->r);
    PUT(p, snap->b);
    for (int i = 0; i < N_STRINGS; ++i) {
        const size_t n = strlen(snap->s[i]) + 1;
        memcpy(p, snap->s[i], n);
        p += n;
    }
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    BEGIN("fmi2DeSerializeFMUstate", ANY_STATE);
    if (serializedState == NULL || FMUstate == NULL)
        return instance_fail(inst, "fmi2DeSerializeFMUstate: serializedState and FMUstate must not be NULL");
    const char *p = (const char *)serializedState, *end = p + size;
    const size_t fixed = sizeof STATE_MAGIC + sizeof MODEL_GUID;
    if (size < fixed || memcmp(p, STATE_MAGIC, sizeof STATE_MAGIC) != 0
        || memcmp(p + sizeof STATE_MAGIC, MODEL_GUID, sizeof MODEL_GUID) != 0)
        return instance_fail(inst, "fmi2DeSerializeFMUstate: the bytes are not an FMU state of this FMU (GUID %s)",
                             MODEL_GUID);
    p += fixed;
    Snapshot *snap = (Snapshot *)calloc(1, sizeof(Snapshot));
    if (snap == NULL)
        return instance_fail(inst, "fmi2DeSerializeFMUstate: out of memory");
    int mode = 0;
    if ((size_t)(end - p) < sizeof mode + sizeof snap->time + sizeof snap->stale + sizeof snap->r + sizeof snap->b) {
        free_snapshot(snap);
        return instance_fail(inst, "fmi2DeSerializeFMUstate: %lu bytes are too few for this FMU's state",
                             (unsigned long)size);
    }
    TAKE(mode, p);
    TAKE(snap->time, p);
    TAKE(snap->stale, p);
    TAKE(snap->r, p);
    TAKE(snap->b, p);
    snap->state = (InstanceState)mode;
    for (int i = 0; i < N_STRINGS; ++i) {
        const char *nul = (const char *)memchr(p, '\0', (size_t)(end - p));
        if (nul == NULL || (snap->s[i] = copy_string(p)) == NULL) {
            free_snapshot(snap);
            return instance_fail(inst, "fmi2DeSerializeFMUstate: %s", nul == NULL ? "the bytes end inside a string"
                                                                                  : "out of memory");
        }
        p = nul + 1;
    }
    if (p != end || !(snap->state & STATE_STATES)) {
        free_snapshot(snap);
        return instance_fail(inst, "fmi2DeSerializeFMUstate: the bytes are not an FMU state of this FMU (%s)",
                             p != end ? "wrong length" : "unknown mode");
    }
    *FMUstate = snap;
    return fmi2OK;
}

/* dvUnknown = J dvKnown, J[i][j] = d unknown_i / d known_j from the model's analytic partial derivatives
 * (providesDirectionalDerivative="true"). */
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    BEGIN("fmi2GetDirectionalDerivative", GET_STATES);
    if ((nUnknown > 0 && (vUnknown_ref == NULL || dvUnknown == NULL)) || (nKnown > 0 && (vKnown_ref == NULL
                                                                                          || dvKnown == NULL)))
        return instance_fail(inst, "fmi2GetDirectionalDerivative: the arrays must not be NULL");
    for (size_t j = 0; j < nKnown; ++j)
        if (lookup(inst, "fmi2GetDirectionalDerivative", vKnown_ref[j], TYPE_REAL) == NULL)
            return fmi2Error;
    for (size_t i = 0; i < nUnknown; ++i) {
        if (lookup(inst, "fmi2GetDirectionalDerivative", vUnknown_ref[i], TYPE_REAL) == NULL)
            return fmi2Error;
        double sum = 0.0;
        for (size_t j = 0; j < nKnown; ++j) {
            double d;
            if (model_partial(inst, vUnknown_ref[i], vKnown_ref[j], &d) != fmi2OK)
                return fmi2Error;
            sum += d * dvKnown[j];
        }
        dvUnknown[i] = sum;
    }
    return fmi2OK;
}

/* ---- Co-Simulation ----------------------------------------------------------------------------------- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    UNSUPPORTED("fmi2SetRealInputDerivatives", "canInterpolateInputs=\"false\": inputs are held over a step");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    UNSUPPORTED("fmi2GetRealOutputDerivatives", "maxOutputDerivativeOrder=\"0\"");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    BEGIN("fmi2DoStep", ST_STEP_COMPLETE);
    if (inst->type != fmi2CoSimulation)
        return instance_fail(inst, "fmi2DoStep: the instance was created for Model Exchange");
    if (!(communicationStepSize > 0.0 && isfinite(communicationStepSize)))
        return instance_fail(inst, "fmi2DoStep: communication step size must be finite and > 0 s, got %.17g",
                             communicationStepSize);
    if (!isfinite(currentCommunicationPoint))
        return instance_fail(inst, "fmi2DoStep: currentCommunicationPoint must be finite, got %.17g",
                             currentCommunicationPoint);
    /* a step starts where the last one ended (or at startTime), up to the rounding of t + h */
    if (fabs(currentCommunicationPoint - inst->time) > TIME_TOLERANCE * fmax(1.0, fabs(inst->time)))
        return instance_fail(inst, "fmi2DoStep: currentCommunicationPoint %.17g s is not where the FMU is (t = "
                             "%.17g s: the end of the last step, or startTime)", currentCommunicationPoint,
                             inst->time);
    instance_log(inst, LOG_logAll, "fmi2DoStep: from t = %.17g s over h = %.17g s", currentCommunicationPoint,
                 communicationStepSize);
    if (model_do_step(inst, currentCommunicationPoint, communicationStepSize) != fmi2OK)
        return fmi2Error;
    inst->time = currentCommunicationPoint + communicationStepSize;
    inst->stale = ~0u;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    UNSUPPORTED("fmi2CancelStep", "fmi2DoStep always completes before it returns");
}

#define NO_ASYNC_STATUS(function)                                                                 \
    Instance *inst = (Instance *)c;                                                               \
    if (inst == NULL)                                                                             \
        return fmi2Error;                                                                         \
    log_message(inst, fmi2Discard, "logStatusDiscard",                                            \
                function ": no asynchronous step status (fmi2DoStep always completes)");          \
    return fmi2Discard

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    (void)s;
    (void)value;
    NO_ASYNC_STATUS("fmi2GetStatus");
}

/* fmi2LastSuccessfulTime: where the last step ended; anything else: no asynchronous status. */
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    if (s == fmi2LastSuccessfulTime && c != NULL && value != NULL) {
        *value = ((Instance *)c)->time;
        return fmi2OK;
    }
    NO_ASYNC_STATUS("fmi2GetRealStatus");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)s;
    (void)value;
    NO_ASYNC_STATUS("fmi2GetIntegerStatus");
}

/* fmi2Terminated: whether the FMU wants the simulation to end (never); anything else: no asynchronous status. */
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    if (s == fmi2Terminated && c != NULL && value != NULL) {
        *value = fmi2False;
        return fmi2OK;
    }
    NO_ASYNC_STATUS("fmi2GetBooleanStatus");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    (void)s;
    (void)value;
    NO_ASYNC_STATUS("fmi2GetStringStatus");
}

/* ---- Model Exchange ----------------------------------------------------------------------------------- */

#define ME_ONLY(function)                                                                          \
    if (inst->type != fmi2ModelExchange)                                                           \
    return instance_fail(inst, "%s: the instance was created for Co-Simulation", function)

fmi2Status fmi2EnterEventMode(fmi2Component c)
{
    BEGIN("fmi2EnterEventMode", ST_EVENT | ST_CONTINUOUS_TIME);
    ME_ONLY("fmi2EnterEventMode");
    inst->state = ST_EVENT;
    instance_log(inst, LOG_logEvents, "fmi2EnterEventMode: event mode at t = %.17g s", inst->time);
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo)
{
    BEGIN("fmi2NewDiscreteStates", ST_EVENT);
    ME_ONLY("fmi2NewDiscreteStates");
    if (eventInfo == NULL)
        return instance_fail(inst, "fmi2NewDiscreteStates: eventInfo must not be NULL");
    /* no discrete states, no events: one pass converges */
    eventInfo->newDiscreteStatesNeeded = fmi2False;
    eventInfo->terminateSimulation = fmi2False;
    eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = fmi2False;
    eventInfo->nextEventTimeDefined = fmi2False;
    eventInfo->nextEventTime = 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c)
{
    BEGIN("fmi2EnterContinuousTimeMode", ST_EVENT);
    ME_ONLY("fmi2EnterContinuousTimeMode");
    inst->state = ST_CONTINUOUS_TIME;
    instance_log(inst, LOG_logEvents, "fmi2EnterContinuousTimeMode: continuous-time mode at t = %.17g s",
                 inst->time);
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    BEGIN("fmi2CompletedIntegratorStep", ST_CONTINUOUS_TIME);
    ME_ONLY("fmi2CompletedIntegratorStep");
    if (enterEventMode == NULL || terminateSimulation == NULL)
        return instance_fail(inst, "fmi2CompletedIntegratorStep: enterEventMode and terminateSimulation must "
                             "not be NULL");
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time)
{
    BEGIN("fmi2SetTime", ST_EVENT | ST_CONTINUOUS_TIME);
    ME_ONLY("fmi2SetTime");
    if (!isfinite(time))
        return instance_fail(inst, "fmi2SetTime: time must be finite, got %.17g", time);
    inst->time = time;
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx)
{
    BEGIN("fmi2SetContinuousStates", ST_CONTINUOUS_TIME);
    ME_ONLY("fmi2SetContinuousStates");
    if (nx != (size_t)N_STATES)
        return instance_fail(inst, "fmi2SetContinuousStates: nx = %lu, this FMU has %d continuous states",
                             (unsigned long)nx, N_STATES);
#if N_STATES > 0
    if (x == NULL)
        return instance_fail(inst, "fmi2SetContinuousStates: x must not be NULL");
    for (size_t i = 0; i < nx; ++i)
        if (!isfinite(x[i]))
            return instance_fail(inst, "fmi2SetContinuousStates: state %s must be finite, got %.17g",
                                 VARIABLES[STATE_VRS[i]].name, x[i]);
    for (size_t i = 0; i < nx; ++i)
        inst->r[STATE_VRS[i]] = x[i];
    inst->stale = ~0u;
#else
    (void)x;
#endif
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx)
{
    BEGIN("fmi2GetDerivatives", ST_INITIALIZATION | ST_EVENT | ST_CONTINUOUS_TIME | ST_TERMINATED | ST_ERROR);
    ME_ONLY("fmi2GetDerivatives");
    if (nx != (size_t)N_STATES)
        return instance_fail(inst, "fmi2GetDerivatives: nx = %lu, this FMU has %d continuous states",
                             (unsigned long)nx, N_STATES);
#if N_STATES > 0
    if (derivatives == NULL)
        return instance_fail(inst, "fmi2GetDerivatives: derivatives must not be NULL");
    for (size_t i = 0; i < nx; ++i) {
        if (model_update(inst, DERIVATIVE_VRS[i]) != fmi2OK)
            return fmi2Error;
        derivatives[i] = inst->r[DERIVATIVE_VRS[i]];
    }
#else
    (void)derivatives;
#endif
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni)
{
    (void)eventIndicators;
    BEGIN("fmi2GetEventIndicators", ST_INITIALIZATION | ST_EVENT | ST_CONTINUOUS_TIME | ST_TERMINATED | ST_ERROR);
    ME_ONLY("fmi2GetEventIndicators");
    if (ni != 0)
        return instance_fail(inst, "fmi2GetEventIndicators: ni = %lu, this FMU has no event indicators",
                             (unsigned long)ni);
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx)
{
    BEGIN("fmi2GetContinuousStates", ST_INITIALIZATION | ST_EVENT | ST_CONTINUOUS_TIME | ST_TERMINATED | ST_ERROR);
    ME_ONLY("fmi2GetContinuousStates");
    if (nx != (size_t)N_STATES)
        return instance_fail(inst, "fmi2GetContinuousStates: nx = %lu, this FMU has %d continuous states",
                             (unsigned long)nx, N_STATES);
#if N_STATES > 0
    if (x == NULL)
        return instance_fail(inst, "fmi2GetContinuousStates: x must not be NULL");
    for (size_t i = 0; i < nx; ++i)
        x[i] = inst->r[STATE_VRS[i]];
#else
    (void)x;
#endif
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx)
{
    BEGIN("fmi2GetNominalsOfContinuousStates", ANY_STATE);
    ME_ONLY("fmi2GetNominalsOfContinuousStates");
    if (nx != (size_t)N_STATES)
        return instance_fail(inst, "fmi2GetNominalsOfContinuousStates: nx = %lu, this FMU has %d continuous "
                             "states", (unsigned long)nx, N_STATES);
    if (nx > 0 && x_nominal == NULL)
        return instance_fail(inst, "fmi2GetNominalsOfContinuousStates: x_nominal must not be NULL");
    for (size_t i = 0; i < nx; ++i)
        x_nominal[i] = 1.0;
    return fmi2OK;
}
