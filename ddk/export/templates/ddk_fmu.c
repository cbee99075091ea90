/* An FMI 2.0 co-simulation slave of a trained DDK model (ddk/export/fmu.py writes this FMU).
 *
 * The model itself (sizes, weights, normalisation, read-out, pose) is ddk_model.h, generated
 * from the model folder; this file is the same for every model. It steps the model's own
 * 20 ms grid: z' = A z + B u on normalised values, the state read from z, the pose integrated
 * by the trapezoidal rule where the model does that (ddk.kinematics.integrate_pose), exactly
 * as ddk.model.KoopmanPredictor.predict does, in float64.
 *
 * Rebuild (the FMI 2.0 headers fmi2Functions.h, fmi2FunctionTypes.h, fmi2TypesPlatform.h are
 * the standard's; fmpy ships them in fmpy/c-code):
 *     gcc -std=c99 -O3 -fPIC -shared -I<fmi2 headers> ddk_fmu.c -o <modelIdentifier>.so -lm
 * -std=c99 (ISO mode) keeps gcc from contracting a*b+c into fused multiply-adds, which would
 * change the rounding against the Python model.
 *
 * Value references: 0..M-1 the outputs (the state), M..M+N-1 the inputs (the controls),
 * M+N..2M+N-1 the parameters (the initial state). At start the encoder's c-frame history is
 * the initial state repeated c times.
 */
#include <math.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define DDK_ACT_NONE 0
#define DDK_ACT_RELU 1
#define DDK_ACT_ELU 2
#define DDK_ACT_TANH 3
#define DDK_ACT_GELU 4
#define DDK_ACT_SILU 5

#define DDK_READOUT_PAPER 0
#define DDK_READOUT_RESIDUAL 1
#define DDK_READOUT_MODES 2

typedef struct {
    int in, out;
    const double *Wt; /* (in, out): torch's nn.Linear.weight transposed, so a layer is a sum of columns */
    const double *b; /* (out,) */
    int act;         /* the activation after the layer, DDK_ACT_NONE after the last */
} ddk_layer;

#include "ddk_model.h"

#define VR_OUT 0
#define VR_IN DDK_M
#define VR_PAR (DDK_M + DDK_N)
#define N_VR (2 * DDK_M + DDK_N)

typedef enum { MODE_INSTANTIATED, MODE_INIT, MODE_STEP, MODE_TERMINATED, MODE_ERROR } ddk_mode;

/* Everything that evolves: a plain struct, so FMU states are copies of it. */
typedef struct {
    double init[DDK_M]; /* parameters: the initial state, physical units, fixed frame */
    double u[DDK_N];    /* inputs: the controls, physical units */
    double z[DDK_K];    /* latent, normalised */
    double w[DDK_N];    /* the controls through the actuators' lag (DDK_INPUT_LAG), normalised: what B multiplies */
    double s[DDK_M];    /* the current state in the model's frame, physical units */
    double origin[3];   /* canonical frame: the pose of the initial state */
    double out[DDK_M];  /* the outputs: s in the fixed frame */
    double time;
    long steps;
    ddk_mode mode;
} ddk_state;

typedef struct {
    ddk_state st;
    fmi2CallbackFunctions cb;
    char name[256];
    int logging;
} ddk_instance;

/* -- the model -------------------------------------------------------------------------------- */

static double activate(int act, double a) {
    switch (act) {
    case DDK_ACT_RELU: return a > 0.0 ? a : 0.0;
    case DDK_ACT_ELU: return a > 0.0 ? a : DDK_ELU_ALPHA * expm1(a);
    case DDK_ACT_TANH: return tanh(a);
    case DDK_ACT_GELU: return 0.5 * a * (1.0 + erf(a / sqrt(2.0)));
    case DDK_ACT_SILU: return a / (1.0 + exp(-a));
    default: return a;
    }
}

static void mlp(const ddk_layer *layers, int n_layers, const double *x, double *y) {
    double a[DDK_MAX_WIDTH], b[DDK_MAX_WIDTH];
    int i, o, l, width = layers[0].in;
    memcpy(a, x, sizeof(double) * (size_t)width);
    for (l = 0; l < n_layers; l++) {
        const ddk_layer *L = &layers[l];
        /* input-major: every output's sum still runs over the inputs in order (the same rounding as
           a dot product per output), but the inner loop is over independent outputs, which the
           compiler vectorises without reassociating anything */
        for (o = 0; o < L->out; o++) b[o] = 0.0;
        for (i = 0; i < L->in; i++) {
            const double ai = a[i], *w = L->Wt + (size_t)i * (size_t)L->out;
            for (o = 0; o < L->out; o++) b[o] += w[o] * ai;
        }
        for (o = 0; o < L->out; o++) b[o] = activate(L->act, b[o] + L->b[o]);
        width = L->out;
        memcpy(a, b, sizeof(double) * (size_t)width);
    }
    memcpy(y, a, sizeof(double) * (size_t)width);
}

/* z of c normalised frames (oldest first, the current state last): [s; encoder(frames)] or encoder(frames). */
static void lift(const double frames[DDK_C * DDK_M], double z[DDK_K]) {
    int off = 0;
#if DDK_CONCAT_STATE
    memcpy(z, frames + (DDK_C - 1) * DDK_M, sizeof(double) * DDK_M);
    off = DDK_M;
#endif
#if DDK_N_FEATURES > 0
    mlp(DDK_ENCODER, DDK_ENCODER_LAYERS, frames, z + off);
#else
    (void)off;
#endif
}

/* The normalised state read from z by the model's read-out (ddk.model.KoopmanNet.read). */
static void readout(const double z[DDK_K], double s[DDK_M]) {
#if DDK_READOUT == DDK_READOUT_PAPER
    mlp(DDK_DECODER, DDK_DECODER_LAYERS, z, s);
#else
    /* s = z[:m] + h(z) - h(pi(z)) (+ C (z - pi(z))), pi(z) = [z[:m]; encoder(z[:m])] */
    double zp[DDK_K], h[DDK_M], hp[DDK_M];
    int i, j;
    lift(z, zp); /* c = 1: the state part of z is the one frame */
    mlp(DDK_DECODER, DDK_DECODER_LAYERS, z, h);
    mlp(DDK_DECODER, DDK_DECODER_LAYERS, zp, hp);
    for (i = 0; i < DDK_M; i++) s[i] = z[i] + h[i] - hp[i];
#if DDK_READOUT == DDK_READOUT_MODES
    for (i = 0; i < DDK_M; i++) {
        double acc = 0.0;
        for (j = 0; j < DDK_K; j++) acc += (z[j] - zp[j]) * DDK_MODES[i][j];
        s[i] += acc;
    }
#else
    (void)j;
#endif
#endif
}

static void read_physical(const double z[DDK_K], double s[DDK_M]) {
    double sn[DDK_M];
    int i;
    readout(z, sn);
    for (i = 0; i < DDK_M; i++) s[i] = sn[i] * DDK_STATE_SCALE[i] + DDK_STATE_CENTER[i];
}

/* The outputs: the model-frame state moved back into the fixed frame (ddk.frames.from_vehicle_frame). */
static void publish(ddk_state *st) {
    memcpy(st->out, st->s, sizeof st->out);
#if DDK_CANONICAL_FRAME
    {
        double c = cos(st->origin[2]), sn = sin(st->origin[2]);
        st->out[0] = c * st->s[0] - sn * st->s[1] + st->origin[0];
        st->out[1] = sn * st->s[0] + c * st->s[1] + st->origin[1];
        st->out[2] = st->s[2] + st->origin[2];
    }
#endif
}

/* The state at the start: the history is the initial state repeated c times. */
static void start(ddk_state *st) {
    double frame[DDK_M], frames[DDK_C * DDK_M];
    int i, k;
    memcpy(frame, st->init, sizeof frame);
#if DDK_CANONICAL_FRAME
    {
        /* ddk.frames.to_vehicle_frame with the current state's pose as the origin */
        double c, sn, dx, dy;
        memcpy(st->origin, st->init, sizeof st->origin);
        c = cos(st->origin[2]);
        sn = sin(st->origin[2]);
        dx = st->init[0] - st->origin[0];
        dy = st->init[1] - st->origin[1];
        frame[0] = c * dx + sn * dy;
        frame[1] = -sn * dx + c * dy;
        frame[2] = st->init[2] - st->origin[2];
    }
#else
    memset(st->origin, 0, sizeof st->origin);
#endif
    for (k = 0; k < DDK_C; k++)
        for (i = 0; i < DDK_M; i++) frames[k * DDK_M + i] = (frame[i] - DDK_STATE_CENTER[i]) / DDK_STATE_SCALE[i];
    lift(frames, st->z);
    read_physical(st->z, st->s); /* step 0 as predict gives it: the read-out of z_0 (the pose integrates from it) */
    st->steps = 0;
    publish(st);
}

/* One 20 ms step with the controls u held. */
static void step(ddk_state *st) {
    double un[DDK_N], z[DDK_K], v[DDK_M];
    int i, j;
    for (j = 0; j < DDK_N; j++) un[j] = (st->u[j] - DDK_CONTROL_CENTER[j]) / DDK_CONTROL_SCALE[j];
    /* the actuators' lag (ddk.input_lag), settled at the first step's command as predict starts it; a = 0: w = u */
    for (j = 0; j < DDK_N; j++) st->w[j] = st->steps == 0 ? un[j] : DDK_INPUT_LAG[j] * st->w[j] + (1.0 - DDK_INPUT_LAG[j]) * un[j];
    for (i = 0; i < DDK_K; i++) {
        double az = 0.0, bu = 0.0;
        for (j = 0; j < DDK_K; j++) az += DDK_A[i][j] * st->z[j];
        for (j = 0; j < DDK_N; j++) bu += DDK_B[i][j] * st->w[j];
        z[i] = az + bu;
    }
    memcpy(st->z, z, sizeof z);
    read_physical(st->z, v);
#if DDK_POSE_KINEMATIC
    {
        /* trapezoidal rule over the step: the yaw from the yaw rate, then the position from the
           body velocities rotated by the yaw at either end (ddk.kinematics.integrate_pose) */
        const double half = 0.5 * DDK_DT;
        double yaw0 = st->s[2], yaw1 = yaw0 + half * (st->s[5] + v[5]);
        double c0 = cos(yaw0), s0 = sin(yaw0), c1 = cos(yaw1), s1 = sin(yaw1);
#ifdef DDK_POSE_SCALE_X
        /* the body velocities times the model's velocity scale in the position's integral (train.pose_scale) */
        double vx0 = DDK_POSE_SCALE_X * st->s[3], vy0 = DDK_POSE_SCALE_Y * st->s[4], vx1 = DDK_POSE_SCALE_X * v[3], vy1 = DDK_POSE_SCALE_Y * v[4];
#else
        double vx0 = st->s[3], vy0 = st->s[4], vx1 = v[3], vy1 = v[4];
#endif
        double xd0 = vx0 * c0 - vy0 * s0, yd0 = vx0 * s0 + vy0 * c0;
        double xd1 = vx1 * c1 - vy1 * s1, yd1 = vx1 * s1 + vy1 * c1;
        v[0] = st->s[0] + half * (xd0 + xd1);
        v[1] = st->s[1] + half * (yd0 + yd1);
        v[2] = yaw1;
    }
#endif
    memcpy(st->s, v, sizeof v);
    st->steps++;
    publish(st);
}

/* -- FMI 2.0 ---------------------------------------------------------------------------------- */

static void logf_(ddk_instance *inst, fmi2Status status, const char *msg) {
    if (inst->cb.logger) inst->cb.logger(inst->cb.componentEnvironment, inst->name, status, "logStatusError", "%s", msg);
}

static fmi2Status fail(ddk_instance *inst, const char *msg) {
    logf_(inst, fmi2Error, msg);
    return fmi2Error;
}

static void defaults(ddk_state *st) {
    int i;
    memset(st, 0, sizeof *st);
    for (i = 0; i < DDK_M; i++) st->init[i] = DDK_INIT_START[i];
    for (i = 0; i < DDK_N; i++) st->u[i] = DDK_INPUT_START[i];
    st->mode = MODE_INSTANTIATED;
    start(st);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories, const fmi2String categories[]) {
    (void)nCategories;
    (void)categories;
    ((ddk_instance *)c)->logging = loggingOn;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID, fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible, fmi2Boolean loggingOn) {
    ddk_instance *inst;
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions || !functions->allocateMemory || !functions->freeMemory) return NULL;
    if (fmuType != fmi2CoSimulation || !fmuGUID || strcmp(fmuGUID, DDK_GUID) != 0) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                              fmuType != fmi2CoSimulation ? "this FMU is co-simulation only" : "GUID differs from the FMU's (%s)", DDK_GUID);
        return NULL;
    }
    inst = (ddk_instance *)functions->allocateMemory(1, sizeof(ddk_instance));
    if (!inst) return NULL;
    inst->cb = *functions;
    strncpy(inst->name, instanceName ? instanceName : "", sizeof inst->name - 1);
    inst->name[sizeof inst->name - 1] = '\0';
    inst->logging = loggingOn;
    defaults(&inst->st);
    return inst;
}

void fmi2FreeInstance(fmi2Component c) {
    ddk_instance *inst = (ddk_instance *)c;
    if (inst) inst->cb.freeMemory(inst);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    ddk_instance *inst = (ddk_instance *)c;
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (inst->st.mode != MODE_INSTANTIATED) return fail(inst, "fmi2SetupExperiment is only allowed after fmi2Instantiate");
    inst->st.time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ddk_instance *inst = (ddk_instance *)c;
    if (inst->st.mode != MODE_INSTANTIATED) return fail(inst, "fmi2EnterInitializationMode is only allowed after fmi2Instantiate");
    inst->st.mode = MODE_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ddk_instance *inst = (ddk_instance *)c;
    if (inst->st.mode != MODE_INIT) return fail(inst, "fmi2ExitInitializationMode is only allowed in initialization mode");
    start(&inst->st);
    inst->st.mode = MODE_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ((ddk_instance *)c)->st.mode = MODE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    ddk_instance *inst = (ddk_instance *)c;
    defaults(&inst->st);
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    ddk_instance *inst = (ddk_instance *)c;
    size_t i;
    for (i = 0; i < nvr; i++) {
        fmi2ValueReference r = vr[i];
        if (r < VR_IN) value[i] = inst->st.out[r - VR_OUT];
        else if (r < VR_PAR) value[i] = inst->st.u[r - VR_IN];
        else if (r < N_VR) value[i] = inst->st.init[r - VR_PAR];
        else return fail(inst, "fmi2GetReal: unknown value reference");
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    ddk_instance *inst = (ddk_instance *)c;
    size_t i;
    int restart = 0;
    for (i = 0; i < nvr; i++) {
        fmi2ValueReference r = vr[i];
        if (r < VR_IN) return fail(inst, "fmi2SetReal: the outputs cannot be set");
        if (r < VR_PAR) {
            inst->st.u[r - VR_IN] = value[i];
        } else if (r < N_VR) {
            if (inst->st.mode != MODE_INSTANTIATED && inst->st.mode != MODE_INIT)
                return fail(inst, "fmi2SetReal: the initial state is fixed after initialization");
            inst->st.init[r - VR_PAR] = value[i];
            restart = 1;
        } else {
            return fail(inst, "fmi2SetReal: unknown value reference");
        }
    }
    if (restart) start(&inst->st); /* the outputs in initialization mode are those of the new initial state */
    return fmi2OK;
}

static fmi2Status no_variables(fmi2Component c, size_t nvr, const char *what) {
    return nvr == 0 ? fmi2OK : fail((ddk_instance *)c, what);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    (void)vr;
    (void)value;
    return no_variables(c, nvr, "fmi2GetInteger: this FMU has no Integer variables");
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    (void)vr;
    (void)value;
    return no_variables(c, nvr, "fmi2GetBoolean: this FMU has no Boolean variables");
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    (void)vr;
    (void)value;
    return no_variables(c, nvr, "fmi2GetString: this FMU has no String variables");
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    (void)vr;
    (void)value;
    return no_variables(c, nvr, "fmi2SetInteger: this FMU has no Integer variables");
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    (void)vr;
    (void)value;
    return no_variables(c, nvr, "fmi2SetBoolean: this FMU has no Boolean variables");
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    (void)vr;
    (void)value;
    return no_variables(c, nvr, "fmi2SetString: this FMU has no String variables");
}

/* FMU states: copies of the state struct (a rollout can branch from a saved state). */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    ddk_instance *inst = (ddk_instance *)c;
    if (!*FMUstate) *FMUstate = inst->cb.allocateMemory(1, sizeof(ddk_state));
    if (!*FMUstate) return fail(inst, "fmi2GetFMUstate: out of memory");
    memcpy(*FMUstate, &inst->st, sizeof(ddk_state));
    return fmi2OK;
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    ddk_instance *inst = (ddk_instance *)c;
    if (!FMUstate) return fail(inst, "fmi2SetFMUstate: no state");
    memcpy(&inst->st, FMUstate, sizeof(ddk_state));
    return fmi2OK;
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    ddk_instance *inst = (ddk_instance *)c;
    if (*FMUstate) inst->cb.freeMemory(*FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    (void)c;
    (void)FMUstate;
    *size = sizeof(ddk_state);
    return fmi2OK;
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    if (size < sizeof(ddk_state)) return fail((ddk_instance *)c, "fmi2SerializeFMUstate: buffer too small");
    memcpy(serializedState, FMUstate, sizeof(ddk_state));
    return fmi2OK;
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size, fmi2FMUstate *FMUstate) {
    ddk_instance *inst = (ddk_instance *)c;
    if (size != sizeof(ddk_state)) return fail(inst, "fmi2DeSerializeFMUstate: not a state of this FMU (size differs)");
    if (!*FMUstate) *FMUstate = inst->cb.allocateMemory(1, sizeof(ddk_state));
    if (!*FMUstate) return fail(inst, "fmi2DeSerializeFMUstate: out of memory");
    memcpy(*FMUstate, serializedState, sizeof(ddk_state));
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    return fail((ddk_instance *)c, "fmi2GetDirectionalDerivative: not provided (providesDirectionalDerivative=false)");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return fail((ddk_instance *)c, "fmi2SetRealInputDerivatives: the inputs are held over a step (canInterpolateInputs=false)");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return fail((ddk_instance *)c, "fmi2GetRealOutputDerivatives: not provided (maxOutputDerivativeOrder=0)");
}

/* A step of n * 20 ms (n >= 1) is n model steps with the inputs held; any other step is refused:
   the model is a map on its 20 ms grid, not a differential equation to sample anywhere. */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    ddk_instance *inst = (ddk_instance *)c;
    double n = floor(communicationStepSize / DDK_DT + 0.5);
    long k;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (inst->st.mode != MODE_STEP) return fail(inst, "fmi2DoStep is only allowed after fmi2ExitInitializationMode");
    if (!(n >= 1.0) || fabs(communicationStepSize - n * DDK_DT) > 1e-6 * DDK_DT) {
        char msg[160];
        snprintf(msg, sizeof msg, "fmi2DoStep: step %.17g s is not a multiple of the model's %g s grid", communicationStepSize, DDK_DT);
        return fail(inst, msg);
    }
    for (k = 0; k < (long)n; k++) step(&inst->st);
    inst->st.time = currentCommunicationPoint + communicationStepSize;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) { return fail((ddk_instance *)c, "fmi2CancelStep: doStep never returns pending"); }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s;
    (void)c;
    *value = fmi2OK;
    return fmi2OK;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    ddk_instance *inst = (ddk_instance *)c;
    if (s != fmi2LastSuccessfulTime) return fmi2Discard;
    *value = inst->st.time;
    return fmi2OK;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)c;
    (void)s;
    (void)value;
    return fmi2Discard;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)c;
    if (s != fmi2Terminated) return fmi2Discard;
    *value = fmi2False;
    return fmi2OK;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)c;
    (void)s;
    (void)value;
    return fmi2Discard;
}
