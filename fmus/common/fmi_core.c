/* fmi_core.c - instance state, variable access rules, the RK4 doStep solver, logging.
 * Shared by fmi2.c and fmi3.c; never edited per plant. */
#include "fmi_core.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Upper bound on RK4 substeps in one doStep, so a huge step fails instead of hanging. */
#define MAX_SUBSTEPS 100000000.0

static const char *const mode_names[] = {
    "instantiated", "initialization", "step", "event", "continuous-time", "terminated"
};

static const char *const causality_names[] = {
    "independent", "parameter", "calculatedParameter", "input", "output", "local"
};

bool core_init(Instance *inst, const char *name, bool is_cs, bool logging_on, CoreLogger logger)
{
    const ModelInfo *mi = &model_info;
    size_t len = strlen(name ? name : "");
    inst->name = malloc(len + 1);
    inst->v = malloc(sizeof(double) * mi->n_vars);
    /* work: one value array for stage evaluation + x0, x, 4 stages of n_states each */
    inst->work = malloc(sizeof(double) * (mi->n_vars + 6u * mi->n_states + 1u));
    if (!inst->name || !inst->v || !inst->work) {
        core_release(inst);
        return false;
    }
    memcpy(inst->name, name ? name : "", len + 1);
    memcpy(inst->v, mi->start, sizeof(double) * mi->n_vars);
    inst->mode = MODE_INSTANTIATED;
    inst->is_cs = is_cs;
    inst->logging_on = logging_on;
    inst->logger = logger;
    return true;
}

void core_release(Instance *inst)
{
    free(inst->name);
    free(inst->v);
    free(inst->work);
    inst->name = NULL;
    inst->v = NULL;
    inst->work = NULL;
}

void core_log(const Instance *inst, CoreStatus status, const char *category, const char *fmt, ...)
{
    char message[512];
    va_list args;
    if (!inst || !inst->logger) return;
    if (status < CORE_ERROR && !inst->logging_on) return;
    va_start(args, fmt);
    vsnprintf(message, sizeof message, fmt, args);
    va_end(args);
    inst->logger(inst, status, category, message);
}

CoreStatus core_error(const Instance *inst, const char *function, const char *fmt, ...)
{
    char message[400];
    va_list args;
    va_start(args, fmt);
    vsnprintf(message, sizeof message, fmt, args);
    va_end(args);
    core_log(inst, CORE_ERROR, "logStatusError", "%s: %s", function, message);
    return CORE_ERROR;
}

CoreStatus core_unsupported(const Instance *inst, const char *function)
{
    return core_error(inst, function, "not supported by this FMU (%s)", model_info.name);
}

CoreStatus core_check_token(const Instance *inst, const char *token)
{
    if (token && strcmp(token, model_info.token) != 0) {
        return core_error(inst, "instantiate", "instantiation token/GUID '%s' does not match "
                          "the FMU's '%s'", token, model_info.token);
    }
    return CORE_OK;
}

CoreStatus core_require_mode(const Instance *inst, const char *function, unsigned allowed_modes)
{
    if (!(allowed_modes & MODE_BIT(inst->mode))) {
        return core_error(inst, function, "not allowed in %s mode", mode_names[inst->mode]);
    }
    return CORE_OK;
}

/* Until initialization is done, states follow the parameters that give their initial value. */
static void update_states_from_start(Instance *inst)
{
    const ModelInfo *mi = &model_info;
    unsigned i;
    if (inst->mode != MODE_INSTANTIATED && inst->mode != MODE_INITIALIZATION) return;
    for (i = 0; i < mi->n_states; i++) {
        inst->v[mi->state_vrs[i]] = inst->v[mi->state_start_vrs[i]];
    }
}

static void update_derivatives(Instance *inst)
{
    const ModelInfo *mi = &model_info;
    double *dx = inst->work + mi->n_vars;
    unsigned i;
    model_derivatives(inst->v, dx);
    for (i = 0; i < mi->n_states; i++) inst->v[mi->derivative_vrs[i]] = dx[i];
}

CoreStatus core_enter_initialization(Instance *inst, const char *function, double start_time)
{
    if (core_require_mode(inst, function, MODE_BIT(MODE_INSTANTIATED))) return CORE_ERROR;
    if (!isfinite(start_time)) return core_error(inst, function, "start time is not finite");
    inst->v[model_info.vr_time] = start_time;
    inst->mode = MODE_INITIALIZATION;
    return CORE_OK;
}

CoreStatus core_exit_initialization(Instance *inst, const char *function)
{
    if (core_require_mode(inst, function, MODE_BIT(MODE_INITIALIZATION))) return CORE_ERROR;
    update_states_from_start(inst);
    update_derivatives(inst);
    inst->mode = inst->is_cs ? MODE_STEP : MODE_EVENT;
    return CORE_OK;
}

CoreStatus core_terminate(Instance *inst, const char *function)
{
    unsigned allowed = MODE_BIT(MODE_STEP) | MODE_BIT(MODE_EVENT) | MODE_BIT(MODE_CONTINUOUS_TIME);
    if (core_require_mode(inst, function, allowed)) return CORE_ERROR;
    inst->mode = MODE_TERMINATED;
    return CORE_OK;
}

CoreStatus core_reset(Instance *inst, const char *function)
{
    if (!model_info.can_reset) return core_error(inst, function, "reset not supported");
    memcpy(inst->v, model_info.start, sizeof(double) * model_info.n_vars);
    inst->mode = MODE_INSTANTIATED;
    return CORE_OK;
}

static CoreStatus check_vr(const Instance *inst, const char *function, unsigned vr)
{
    if (vr >= model_info.n_vars) {
        return core_error(inst, function, "unknown value reference %u", vr);
    }
    return CORE_OK;
}

CoreStatus core_get_real(Instance *inst, const char *function, const unsigned vr[], size_t nvr,
                         double values[])
{
    size_t i;
    if (nvr > 0 && (!vr || !values)) return core_error(inst, function, "NULL argument");
    for (i = 0; i < nvr; i++) {
        if (check_vr(inst, function, vr[i])) return CORE_ERROR;
    }
    update_states_from_start(inst);
    update_derivatives(inst);
    for (i = 0; i < nvr; i++) values[i] = inst->v[vr[i]];
    return CORE_OK;
}

static CoreStatus check_settable(const Instance *inst, const char *function, unsigned vr)
{
    const ModelInfo *mi = &model_info;
    const char *name = mi->names[vr];
    unsigned char causality = mi->causality[vr];
    unsigned char variability = mi->variability[vr];
    bool before_init = inst->mode == MODE_INSTANTIATED || inst->mode == MODE_INITIALIZATION;

    if (inst->mode == MODE_TERMINATED) {
        return core_error(inst, function, "cannot set '%s' after termination", name);
    }
    if (variability == VARIABILITY_CONSTANT) {
        return core_error(inst, function, "'%s' (value reference %u) is a constant and cannot "
                          "be set", name, vr);
    }
    if (causality == CAUSALITY_INDEPENDENT) {
        return core_error(inst, function, "'%s' is the independent variable: use SetTime or "
                          "doStep to change it", name);
    }
    if (causality == CAUSALITY_INPUT) return CORE_OK;
    if (causality == CAUSALITY_PARAMETER) {
        if (variability == VARIABILITY_FIXED && !before_init) {
            return core_error(inst, function, "'%s' is a fixed parameter and cannot be set after "
                              "initialization (mode: %s); reset the FMU first", name,
                              mode_names[inst->mode]);
        }
        return CORE_OK;
    }
    return core_error(inst, function, "'%s' has causality %s and cannot be set", name,
                      causality_names[causality]);
}

CoreStatus core_set_real(Instance *inst, const char *function, const unsigned vr[], size_t nvr,
                         const double values[])
{
    size_t i;
    if (nvr > 0 && (!vr || !values)) return core_error(inst, function, "NULL argument");
    for (i = 0; i < nvr; i++) {
        if (check_vr(inst, function, vr[i])) return CORE_ERROR;
        if (check_settable(inst, function, vr[i])) return CORE_ERROR;
        if (!isfinite(values[i])) {
            return core_error(inst, function, "value of '%s' is not finite",
                              model_info.names[vr[i]]);
        }
    }
    for (i = 0; i < nvr; i++) inst->v[vr[i]] = values[i];
    return CORE_OK;
}

/* One classic RK4 substep of size dt on the states x (n of them) at time t; w is a copy of the
 * value array used to evaluate the stages (inputs and parameters are held in it). */
static void rk4_substep(double *w, double t, double dt, double *x, double *k1, double *k2,
                        double *k3, double *k4, double *xs)
{
    const ModelInfo *mi = &model_info;
    unsigned n = mi->n_states, i;
    static const double c[4] = {0.0, 0.5, 0.5, 1.0};
    double *k[4];
    unsigned s;
    k[0] = k1;
    k[1] = k2;
    k[2] = k3;
    k[3] = k4;
    for (s = 0; s < 4; s++) {
        for (i = 0; i < n; i++) {
            xs[i] = s == 0 ? x[i] : x[i] + c[s] * dt * k[s - 1][i];
            w[mi->state_vrs[i]] = xs[i];
        }
        w[mi->vr_time] = t + c[s] * dt;
        model_derivatives(w, k[s]);
    }
    for (i = 0; i < n; i++) {
        x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
}

CoreStatus core_do_step(Instance *inst, const char *function, double t, double h)
{
    const ModelInfo *mi = &model_info;
    unsigned n = mi->n_states, i;
    double *w = inst->work;
    double *x = w + mi->n_vars;
    double *k1 = x + n, *k2 = k1 + n, *k3 = k2 + n, *k4 = k3 + n, *xs = k4 + n;
    double max_substep = inst->v[mi->vr_max_substep];
    double ratio, dt;
    long substeps, j;

    if (!inst->is_cs) return core_error(inst, function, "instance is not Co-Simulation");
    if (inst->mode == MODE_INSTANTIATED || inst->mode == MODE_INITIALIZATION) {
        return core_error(inst, function, "not initialized: call ExitInitializationMode before "
                          "the first step");
    }
    if (core_require_mode(inst, function, MODE_BIT(MODE_STEP))) return CORE_ERROR;
    if (!isfinite(t)) return core_error(inst, function, "communication point is not finite");
    if (!(h > 0.0) || !isfinite(h)) {
        return core_error(inst, function, "communication step size must be positive and "
                          "finite, got %g", h);
    }
    if (!(max_substep > 0.0) || !isfinite(max_substep)) {
        return core_error(inst, function, "%s must be positive, got %g",
                          mi->names[mi->vr_max_substep], max_substep);
    }
    ratio = h / max_substep;
    if (ratio > MAX_SUBSTEPS) {
        return core_error(inst, function, "step %g s needs more than %.0f substeps of %g s",
                          h, MAX_SUBSTEPS, max_substep);
    }
    /* equal substeps no larger than max_substep; the tolerance keeps 1e-3/1e-4 at 10 */
    substeps = (long)ceil(ratio * (1.0 - 1e-12));
    if (substeps < 1) substeps = 1;
    dt = h / (double)substeps;

    memcpy(w, inst->v, sizeof(double) * mi->n_vars);
    for (i = 0; i < n; i++) x[i] = inst->v[mi->state_vrs[i]];
    for (j = 0; j < substeps; j++) {
        rk4_substep(w, t + (double)j * dt, dt, x, k1, k2, k3, k4, xs);
    }
    for (i = 0; i < n; i++) {
        if (!isfinite(x[i])) {
            return core_error(inst, function, "state '%s' became non-finite at t = %g",
                              mi->names[mi->state_vrs[i]], t + h);
        }
    }
    for (i = 0; i < n; i++) inst->v[mi->state_vrs[i]] = x[i];
    inst->v[mi->vr_time] = t + h;   /* exact end of the step, never accumulated */
    return CORE_OK;
}

#define ME_MODES (MODE_BIT(MODE_EVENT) | MODE_BIT(MODE_CONTINUOUS_TIME))

static CoreStatus check_me(const Instance *inst, const char *function, size_t nx, bool exact)
{
    if (inst->is_cs) return core_error(inst, function, "instance is not Model Exchange");
    if (exact && nx != model_info.n_states) {
        return core_error(inst, function, "expected %u states, got %zu", model_info.n_states, nx);
    }
    return CORE_OK;
}

CoreStatus core_set_time(Instance *inst, const char *function, double t)
{
    if (check_me(inst, function, 0, false)) return CORE_ERROR;
    if (core_require_mode(inst, function, ME_MODES)) return CORE_ERROR;
    if (!isfinite(t)) return core_error(inst, function, "time is not finite");
    inst->v[model_info.vr_time] = t;
    return CORE_OK;
}

CoreStatus core_set_states(Instance *inst, const char *function, const double x[], size_t nx)
{
    unsigned i;
    if (check_me(inst, function, nx, true)) return CORE_ERROR;
    if (core_require_mode(inst, function, ME_MODES)) return CORE_ERROR;
    if (nx > 0 && !x) return core_error(inst, function, "NULL argument");
    for (i = 0; i < model_info.n_states; i++) inst->v[model_info.state_vrs[i]] = x[i];
    return CORE_OK;
}

CoreStatus core_get_states(Instance *inst, const char *function, double x[], size_t nx)
{
    unsigned i;
    if (check_me(inst, function, nx, true)) return CORE_ERROR;
    if (nx > 0 && !x) return core_error(inst, function, "NULL argument");
    update_states_from_start(inst);
    for (i = 0; i < model_info.n_states; i++) x[i] = inst->v[model_info.state_vrs[i]];
    return CORE_OK;
}

CoreStatus core_get_derivatives(Instance *inst, const char *function, double dx[], size_t nx)
{
    unsigned i;
    if (check_me(inst, function, nx, true)) return CORE_ERROR;
    if (nx > 0 && !dx) return core_error(inst, function, "NULL argument");
    update_states_from_start(inst);
    update_derivatives(inst);
    for (i = 0; i < model_info.n_states; i++) dx[i] = inst->v[model_info.derivative_vrs[i]];
    return CORE_OK;
}

CoreStatus core_get_nominals(Instance *inst, const char *function, double x[], size_t nx)
{
    unsigned i;
    if (check_me(inst, function, nx, true)) return CORE_ERROR;
    if (nx > 0 && !x) return core_error(inst, function, "NULL argument");
    for (i = 0; i < model_info.n_states; i++) x[i] = 1.0;
    return CORE_OK;
}

CoreStatus core_get_snapshot(Instance *inst, const char *function, void **snapshot)
{
    CoreSnapshot *s;
    if (!snapshot) return core_error(inst, function, "NULL argument");
    s = *snapshot;
    if (!s) {
        s = calloc(1, sizeof *s);
        if (!s) return core_error(inst, function, "out of memory");
        s->v = malloc(sizeof(double) * model_info.n_vars);
        if (!s->v) {
            free(s);
            return core_error(inst, function, "out of memory");
        }
    }
    s->mode = inst->mode;
    memcpy(s->v, inst->v, sizeof(double) * model_info.n_vars);
    *snapshot = s;
    return CORE_OK;
}

CoreStatus core_set_snapshot(Instance *inst, const char *function, const void *snapshot)
{
    const CoreSnapshot *s = snapshot;
    if (!s) return core_error(inst, function, "NULL FMU state");
    inst->mode = s->mode;
    memcpy(inst->v, s->v, sizeof(double) * model_info.n_vars);
    return CORE_OK;
}

CoreStatus core_free_snapshot(Instance *inst, const char *function, void **snapshot)
{
    CoreSnapshot *s;
    (void)inst;
    (void)function;
    if (!snapshot || !*snapshot) return CORE_OK;
    s = *snapshot;
    free(s->v);
    free(s);
    *snapshot = NULL;
    return CORE_OK;
}
