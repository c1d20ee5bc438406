/* FMI 2.0 co-simulation entry points of the tics runtime (the logic is in core.c). */
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "runtime.h"

#define ANY (RT_INSTANTIATED | RT_INIT | RT_STEP | RT_TERMINATED | RT_FAILED)
#define READABLE (RT_INIT | RT_STEP | RT_TERMINATED | RT_FAILED)
#define WRITABLE (RT_INSTANTIATED | RT_INIT | RT_STEP)

static void log_fmi2(rt_instance *inst, int status, const char *category, const char *message)
{
    const fmi2CallbackFunctions *cb = inst->api;
    if (cb && cb->logger)
        cb->logger(cb->componentEnvironment, inst->name,
                   status == RT_ERROR ? fmi2Error : status == RT_WARNING ? fmi2Warning : fmi2OK,
                   category, message);
}

static fmi2Status status2(int s)
{
    return s == RT_OK ? fmi2OK : s == RT_WARNING ? fmi2Warning : fmi2Error;
}

/* the instance, or return fmi2Error when c is NULL or not a live instance (freed), or the
 * call is not allowed now */
#define BEGIN(fn, modes)                                                                   \
    rt_instance *inst = (rt_instance *)c;                                                  \
    if (!rt_live(inst))                                                                    \
        return fmi2Error;                                                                  \
    if (!rt_allowed(inst, fn, modes))                                                      \
        return fmi2Error;

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    BEGIN("fmi2SetDebugLogging", ANY)
    (void)nCategories;
    (void)categories;
    inst->logging_on = loggingOn != fmi2False;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    (void)fmuResourceLocation;
    (void)visible;
    const rt_model *m = &rt_model_info;
    const char *name = instanceName ? instanceName : "";
    const char *why = NULL;
    if (fmuType != fmi2CoSimulation)
        why = "this FMU supports co-simulation only";
    else if (!fmuGUID || strcmp(fmuGUID, m->token) != 0)
        why = "the GUID does not match the modelDescription.xml this binary was built with";
    if (why) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, name, fmi2Error,
                              "logStatusError", why);
        return NULL;
    }
    return rt_new(m, name, log_fmi2, (void *)functions, loggingOn != fmi2False);
}

void fmi2FreeInstance(fmi2Component c)
{
    /* a second free of the same instance (or a foreign pointer) is ignored */
    if (c && rt_release((rt_instance *)c))
        rt_free((rt_instance *)c);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    BEGIN("fmi2SetupExperiment", RT_INSTANTIATED)
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    return status2(rt_setup(inst, startTime));
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    BEGIN("fmi2EnterInitializationMode", RT_INSTANTIATED)
    return status2(rt_enter_init(inst));
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    BEGIN("fmi2ExitInitializationMode", RT_INIT)
    return status2(rt_exit_init(inst));
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    BEGIN("fmi2Terminate", RT_STEP | RT_FAILED)
    return status2(rt_terminate(inst));
}

fmi2Status fmi2Reset(fmi2Component c)
{
    BEGIN("fmi2Reset", ANY)
    rt_reset(inst);
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    BEGIN("fmi2GetReal", READABLE)
    return rt_get_reals(inst, vr, nvr, value) == RT_OK ? fmi2OK : fmi2Error;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    BEGIN("fmi2GetInteger", READABLE)
    return rt_get_integers(inst, vr, nvr, value) == RT_OK ? fmi2OK : fmi2Error;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    BEGIN("fmi2GetBoolean", READABLE)
    (void)value;
    return nvr ? status2(rt_unknown_vr(inst, "Boolean", vr[0])) : fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{
    BEGIN("fmi2GetString", READABLE)
    (void)value;
    return nvr ? status2(rt_unknown_vr(inst, "String", vr[0])) : fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    BEGIN("fmi2SetReal", WRITABLE)
    return rt_set_reals(inst, vr, nvr, value) == RT_OK ? fmi2OK : fmi2Error;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    BEGIN("fmi2SetInteger", WRITABLE)
    return rt_set_integers(inst, vr, nvr, value) == RT_OK ? fmi2OK : fmi2Error;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    BEGIN("fmi2SetBoolean", WRITABLE)
    (void)value;
    return nvr ? status2(rt_unknown_vr(inst, "Boolean", vr[0])) : fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    BEGIN("fmi2SetString", WRITABLE)
    (void)value;
    return nvr ? status2(rt_unknown_vr(inst, "String", vr[0])) : fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    BEGIN("fmi2GetFMUstate", ANY)
    if (!FMUstate) {
        rt_logf(inst, RT_ERROR, "fmi2GetFMUstate: the state pointer is NULL");
        return fmi2Error;
    }
    rt_state *s = *FMUstate ? (rt_state *)*FMUstate : rt_state_new(inst);
    if (!s) {
        rt_logf(inst, RT_ERROR, "fmi2GetFMUstate: out of memory");
        return fmi2Error;
    }
    if (!rt_state_fits(inst, s, "fmi2GetFMUstate"))
        return fmi2Error;
    rt_state_save(inst, s);
    *FMUstate = s;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    BEGIN("fmi2SetFMUstate", ANY)
    if (!FMUstate) {
        rt_logf(inst, RT_ERROR, "fmi2SetFMUstate: the state is NULL");
        return fmi2Error;
    }
    return status2(rt_state_load(inst, (const rt_state *)FMUstate));
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    BEGIN("fmi2FreeFMUstate", ANY)
    if (FMUstate) {
        free(*FMUstate);
        *FMUstate = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    BEGIN("fmi2SerializedFMUstateSize", ANY)
    (void)FMUstate;
    if (!size)
        return fmi2Error;
    *size = rt_state_size(inst);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serialized[],
                                 size_t size)
{
    BEGIN("fmi2SerializeFMUstate", ANY)
    if (!FMUstate || rt_state_serialize(FMUstate, serialized, size) != RT_OK) {
        rt_logf(inst, RT_ERROR, "fmi2SerializeFMUstate: no state or buffer too small");
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serialized[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    BEGIN("fmi2DeSerializeFMUstate", ANY)
    if (!FMUstate) {
        rt_logf(inst, RT_ERROR, "fmi2DeSerializeFMUstate: the state pointer is NULL");
        return fmi2Error;
    }
    rt_state *s = rt_state_deserialize(inst, serialized, size);
    if (!s)
        return fmi2Error;
    free(*FMUstate);
    *FMUstate = s;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown[],
                                        size_t nUnknown, const fmi2ValueReference vKnown[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[])
{
    BEGIN("fmi2GetDirectionalDerivative", ANY)
    (void)vUnknown; (void)nUnknown; (void)vKnown; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    rt_logf(inst, RT_ERROR, "fmi2GetDirectionalDerivative is not supported");
    return fmi2Error;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[])
{
    BEGIN("fmi2SetRealInputDerivatives", ANY)
    (void)vr; (void)nvr; (void)order; (void)value;
    rt_logf(inst, RT_ERROR, "fmi2SetRealInputDerivatives is not supported "
            "(canInterpolateInputs = false)");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[])
{
    BEGIN("fmi2GetRealOutputDerivatives", ANY)
    (void)vr; (void)nvr; (void)order; (void)value;
    rt_logf(inst, RT_ERROR, "fmi2GetRealOutputDerivatives is not supported "
            "(maxOutputDerivativeOrder = 0)");
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    BEGIN("fmi2DoStep", RT_STEP)
    (void)noSetFMUStatePriorToCurrentPoint;
    return status2(rt_do_step(inst, currentCommunicationPoint, communicationStepSize));
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    BEGIN("fmi2CancelStep", RT_STEP)
    rt_logf(inst, RT_ERROR, "fmi2CancelStep: doStep never returns fmi2Pending");
    return fmi2Error;
}

static fmi2Status no_status(fmi2Component c, const char *fn)
{
    BEGIN(fn, ANY)
    rt_logf(inst, RT_ERROR, "%s: doStep never returns fmi2Pending", fn);
    return fmi2Discard;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    (void)s; (void)value;
    return no_status(c, "fmi2GetStatus");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    BEGIN("fmi2GetRealStatus", ANY)
    if (s == fmi2LastSuccessfulTime) {
        *value = inst->dyn.t;
        return fmi2OK;
    }
    return no_status(c, "fmi2GetRealStatus");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)s; (void)value;
    return no_status(c, "fmi2GetIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    BEGIN("fmi2GetBooleanStatus", ANY)
    if (s == fmi2Terminated) {
        *value = fmi2False;
        return fmi2OK;
    }
    return no_status(c, "fmi2GetBooleanStatus");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    (void)s; (void)value;
    return no_status(c, "fmi2GetStringStatus");
}
