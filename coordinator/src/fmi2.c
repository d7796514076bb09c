/* FMI 2.0 co-simulation interface of an hmas FMU, over the model of fmu_model.h (its state
   type fmu_model, fmu_reset, fmu_outputs, fmu_step and the sizes FMU_N_IN, FMU_N_OUT).
   Value references: the inputs 0 .. FMU_N_IN - 1, then the outputs. Written by hmas; the same
   for every FMU it writes. The FMI types are declared here as the standard defines them. */
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmu_model.h"

typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;

typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum {
    fmi2DoStepStatus,
    fmi2PendingStatus,
    fmi2LastSuccessfulTime,
    fmi2Terminated
} fmi2StatusKind;

typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String,
                                   fmi2String, ...);
typedef void *(*fmi2CallbackAllocateMemory)(size_t, size_t);
typedef void (*fmi2CallbackFreeMemory)(void *);
typedef void (*fmi2StepFinished)(fmi2ComponentEnvironment, fmi2Status);
typedef struct {
    const fmi2CallbackLogger logger;
    const fmi2CallbackAllocateMemory allocateMemory;
    const fmi2CallbackFreeMemory freeMemory;
    const fmi2StepFinished stepFinished;
    const fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

typedef struct {
    fmu_model model;
    double in[FMU_N_IN];
    double time;
    fmi2CallbackLogger logger;
    fmi2CallbackFreeMemory free_memory;
    fmi2ComponentEnvironment env;
    char name[128];
} instance;

static void say(instance *c, fmi2Status status, const char *msg)
{
    if (c != NULL && c->logger != NULL) {
        c->logger(c->env, c->name, status, status == fmi2OK ? "logStatusOK" : "logStatusError",
                  msg);
    }
}

const char *fmi2GetTypesPlatform(void) { return "default"; }
const char *fmi2GetVersion(void) { return "2.0"; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[])
{
    (void)c;
    (void)on;
    (void)n;
    (void)cat;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                              fmi2String resources, const fmi2CallbackFunctions *f,
                              fmi2Boolean visible, fmi2Boolean logging)
{
    instance *c;
    (void)resources;
    (void)visible;
    (void)logging;
    if (f == NULL) {
        return NULL;
    }
    if (type != fmi2CoSimulation || guid == NULL || strcmp(guid, FMU_GUID) != 0) {
        if (f->logger != NULL) {
            f->logger(f->componentEnvironment, name, fmi2Error, "logStatusError",
                      type != fmi2CoSimulation
                          ? "this FMU is for co-simulation only"
                          : "the GUID does not match this FMU's modelDescription.xml");
        }
        return NULL;
    }
    c = f->allocateMemory != NULL ? (instance *)f->allocateMemory(1, sizeof(instance))
                                  : (instance *)calloc(1, sizeof(instance));
    if (c == NULL) {
        return NULL;
    }
    memset(c, 0, sizeof(instance));
    c->logger = f->logger;
    c->free_memory = f->allocateMemory != NULL ? f->freeMemory : NULL;
    c->env = f->componentEnvironment;
    if (name != NULL) {
        strncpy(c->name, name, sizeof(c->name) - 1);
    }
    fmu_reset(&c->model);
    return c;
}

void fmi2FreeInstance(fmi2Component c)
{
    instance *i = (instance *)c;
    if (i == NULL) {
        return;
    }
    if (i->free_memory != NULL) {
        i->free_memory(i);
    } else {
        free(i);
    }
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol,
                               fmi2Real start, fmi2Boolean stopDefined, fmi2Real stop)
{
    (void)tolDefined;
    (void)tol;
    (void)stopDefined;
    (void)stop;
    if (c == NULL) {
        return fmi2Error;
    }
    ((instance *)c)->time = start;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return c ? fmi2OK : fmi2Error; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { return c ? fmi2OK : fmi2Error; }
fmi2Status fmi2Terminate(fmi2Component c) { return c ? fmi2OK : fmi2Error; }

fmi2Status fmi2Reset(fmi2Component c)
{
    instance *i = (instance *)c;
    int k;
    if (i == NULL) {
        return fmi2Error;
    }
    fmu_reset(&i->model);
    for (k = 0; k < FMU_N_IN; k++) {
        i->in[k] = 0.0;
    }
    i->time = 0.0;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[])
{
    instance *i = (instance *)c;
    double out[FMU_N_OUT];
    size_t k;
    if (i == NULL) {
        return fmi2Error;
    }
    fmu_outputs(&i->model, i->in, out);
    for (k = 0; k < n; k++) {
        if (vr[k] < FMU_N_IN) {
            v[k] = i->in[vr[k]];
        } else if (vr[k] < FMU_N_IN + FMU_N_OUT) {
            v[k] = out[vr[k] - FMU_N_IN];
        } else {
            say(i, fmi2Error, "fmi2GetReal: unknown value reference");
            return fmi2Error;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real v[])
{
    instance *i = (instance *)c;
    size_t k;
    if (i == NULL) {
        return fmi2Error;
    }
    for (k = 0; k < n; k++) {
        if (vr[k] >= FMU_N_IN) {
            say(i, fmi2Error, "fmi2SetReal: only the inputs can be set");
            return fmi2Error;
        }
        i->in[vr[k]] = v[k];
    }
    return fmi2OK;
}

/* No Integer, Boolean or String variables. */
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Integer v[])
{
    (void)c;
    (void)vr;
    (void)v;
    return n == 0 ? fmi2OK : fmi2Error;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Boolean v[])
{
    (void)c;
    (void)vr;
    (void)v;
    return n == 0 ? fmi2OK : fmi2Error;
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         fmi2String v[])
{
    (void)c;
    (void)vr;
    (void)v;
    return n == 0 ? fmi2OK : fmi2Error;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Integer v[])
{
    (void)c;
    (void)vr;
    (void)v;
    return n == 0 ? fmi2OK : fmi2Error;
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Boolean v[])
{
    (void)c;
    (void)vr;
    (void)v;
    return n == 0 ? fmi2OK : fmi2Error;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2String v[])
{
    (void)c;
    (void)vr;
    (void)v;
    return n == 0 ? fmi2OK : fmi2Error;
}

/* canGetAndSetFMUstate, canSerializeFMUstate, providesDirectionalDerivative are false. */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    (void)s;
    say((instance *)c, fmi2Error, "fmi2GetFMUstate is not supported");
    return fmi2Error;
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s)
{
    (void)s;
    say((instance *)c, fmi2Error, "fmi2SetFMUstate is not supported");
    return fmi2Error;
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    (void)c;
    (void)s;
    return fmi2Error;
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n)
{
    (void)c;
    (void)s;
    (void)n;
    return fmi2Error;
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n)
{
    (void)c;
    (void)s;
    (void)b;
    (void)n;
    return fmi2Error;
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n,
                                   fmi2FMUstate *s)
{
    (void)c;
    (void)b;
    (void)n;
    (void)s;
    return fmi2Error;
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real du[], fmi2Real dz[])
{
    (void)c;
    (void)u;
    (void)nu;
    (void)z;
    (void)nz;
    (void)du;
    (void)dz;
    return fmi2Error;
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real v[])
{
    (void)c;
    (void)vr;
    (void)n;
    (void)order;
    (void)v;
    return fmi2Error;
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t n, const fmi2Integer order[], fmi2Real v[])
{
    (void)c;
    (void)vr;
    (void)n;
    (void)order;
    (void)v;
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noPrior)
{
    instance *i = (instance *)c;
    (void)noPrior;
    if (i == NULL) {
        return fmi2Error;
    }
#if FMU_FIXED_STEP
    {
        double d = h - FMU_DT;
        if (d < 0.0) {
            d = -d;
        }
        if (d > 1e-9 * FMU_DT) {
            char msg[256];
            sprintf(msg, "this controller runs at its own tick of %.17g s only; the step %.17g s "
                         "is refused (set the master's step to the tick)", FMU_DT, h);
            say(i, fmi2Error, msg);
            return fmi2Error;
        }
    }
#endif
    if (fmu_step(&i->model, i->in, h) != 0) {
        say(i, fmi2Error, "the step must be in (0, 10] s");
        return fmi2Error;
    }
    i->time = t + h;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    (void)c;
    return fmi2Error;
}
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *v)
{
    (void)c;
    (void)s;
    (void)v;
    return fmi2Discard;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *v)
{
    instance *i = (instance *)c;
    if (i == NULL || s != fmi2LastSuccessfulTime) {
        return fmi2Discard;
    }
    *v = i->time;
    return fmi2OK;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *v)
{
    (void)c;
    (void)s;
    (void)v;
    return fmi2Discard;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v)
{
    instance *i = (instance *)c;
    if (i == NULL || s != fmi2Terminated) {
        return fmi2Discard;
    }
    *v = 0;
    return fmi2OK;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *v)
{
    (void)c;
    (void)s;
    (void)v;
    return fmi2Discard;
}
