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
/* Co-Simulation event location: bisection of a substep down to this width [s]... */
#define EVENT_TIME_TOLERANCE 1e-13
/* ...and at most this many events in one doStep (chattering fails instead of hanging). */
#define MAX_EVENTS_PER_STEP 100000L

/* Values stored per instance: every variable, then the domain of each event indicator. */
#define N_VALUES (model_info.n_vars + model_info.n_event_indicators)
#define DOMAINS(inst) ((inst)->v + model_info.n_vars)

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
    inst->v = calloc(N_VALUES, sizeof(double));
    /* work: one value array for stage evaluation + x, 4 stages, stage state, substep start
     * and trial state (n_states each) + the event indicators */
    inst->work = malloc(sizeof(double) * (mi->n_vars + 8u * mi->n_states
                                          + mi->n_event_indicators + 1u));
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

/* ---- event indicators ---- */

/* Scratch for z[] outside doStep (the end of the work array). */
static double *scratch_z(const Instance *inst)
{
    return inst->work + model_info.n_vars + 8u * model_info.n_states;
}

static bool domains_changed(const double *z, const double *domains)
{
    unsigned i;
    for (i = 0; i < model_info.n_event_indicators; i++) {
        if ((z[i] > 0.0) != (domains[i] != 0.0)) return true;
    }
    return false;
}

static void store_domains(const double *z, double *domains)
{
    unsigned i;
    for (i = 0; i < model_info.n_event_indicators; i++) domains[i] = z[i] > 0.0 ? 1.0 : 0.0;
}

/* z[] of the current values, mirrored into the indicator variables. */
static void update_event_indicators(Instance *inst, double *z)
{
    const ModelInfo *mi = &model_info;
    unsigned i;
    model_event_indicators(inst->v, z);
    for (i = 0; i < mi->n_event_indicators; i++) inst->v[mi->event_indicator_vrs[i]] = z[i];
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
    if (model_info.n_event_indicators > 0) {
        double *z = scratch_z(inst);
        update_event_indicators(inst, z);
        store_domains(z, DOMAINS(inst));
    }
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
    model_outputs(inst->v);
    if (model_info.n_event_indicators > 0) update_event_indicators(inst, scratch_z(inst));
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
        if (vr[i] == model_info.vr_fixed_step && values[i] != model_info.start[vr[i]]) {
            /* a sampled law's weights are built for its period: another is another build */
            return core_error(inst, function, "'%s' = %.17g s is built into this FMU (its "
                              "weights are for that period), so %.17g s cannot be set: "
                              "build it again for that period", model_info.names[vr[i]],
                              model_info.start[vr[i]], values[i]);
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

/* z[] at time t for states x, evaluated on the work value array w. */
static void indicators_at(double *w, double t, const double *x, double *z)
{
    const ModelInfo *mi = &model_info;
    unsigned i;
    for (i = 0; i < mi->n_states; i++) w[mi->state_vrs[i]] = x[i];
    w[mi->vr_time] = t;
    model_event_indicators(w, z);
}

/* The event at time te with states x: model_event_update on the instance's values (so that
 * discrete locals it changes persist), then w, x and the stored domains follow. */
static void apply_event(Instance *inst, double *w, double te, double *x, double *z)
{
    const ModelInfo *mi = &model_info;
    unsigned i;
    for (i = 0; i < mi->n_states; i++) inst->v[mi->state_vrs[i]] = x[i];
    inst->v[mi->vr_time] = te;
    model_event_update(inst->v);
    memcpy(w, inst->v, sizeof(double) * mi->n_vars);
    for (i = 0; i < mi->n_states; i++) x[i] = inst->v[mi->state_vrs[i]];
    model_event_indicators(inst->v, z);
    store_domains(z, DOMAINS(inst));
}

/* The RK4 substeps of a doStep of a plant with event indicators. After each substep the
 * domains of z are compared with those at the last event; on a change the crossing is
 * bisected (re-integrating one RK4 step of trial length from the substep start) to
 * EVENT_TIME_TOLERANCE, the event is applied at the first point past the crossing, and the
 * substep continues from there. A domain change at the start of the step (after an input or
 * parameter change) is an event at t. */
static CoreStatus substeps_with_events(Instance *inst, const char *function, double t,
                                       long substeps, double dt, double h)
{
    const ModelInfo *mi = &model_info;
    unsigned n = mi->n_states;
    double *w = inst->work;
    double *x = w + mi->n_vars;
    double *k1 = x + n, *k2 = k1 + n, *k3 = k2 + n, *k4 = k3 + n, *xs = k4 + n;
    double *x0 = xs + n, *xt = x0 + n, *z = xt + n;
    size_t bytes = sizeof(double) * n;
    long events = 0, j;

    indicators_at(w, t, x, z);
    if (domains_changed(z, DOMAINS(inst))) {
        apply_event(inst, w, t, x, z);
        events++;
    }
    for (j = 0; j < substeps; j++) {
        /* without an event, exactly the arithmetic of the plain loop in core_do_step */
        double t_now = t + (double)j * dt, span = dt;
        double t_end = j + 1 == substeps ? t + h : t + (double)(j + 1) * dt;
        for (;;) {
            double lo = 0.0, hi = span;
            memcpy(x0, x, bytes);
            rk4_substep(w, t_now, span, x, k1, k2, k3, k4, xs);
            indicators_at(w, t_now + span, x, z);
            if (!domains_changed(z, DOMAINS(inst))) break;
            while (hi - lo > EVENT_TIME_TOLERANCE) {
                double mid = 0.5 * (lo + hi);
                if (!(mid > lo && mid < hi)) break;
                memcpy(xt, x0, bytes);
                rk4_substep(w, t_now, mid, xt, k1, k2, k3, k4, xs);
                indicators_at(w, t_now + mid, xt, z);
                if (domains_changed(z, DOMAINS(inst))) hi = mid; else lo = mid;
            }
            if (hi < span) {
                memcpy(x, x0, bytes);
                rk4_substep(w, t_now, hi, x, k1, k2, k3, k4, xs);
            }
            if (++events > MAX_EVENTS_PER_STEP) {
                return core_error(inst, function, "more than %ld events in the step from "
                                  "t = %g s (chattering?)", MAX_EVENTS_PER_STEP, t);
            }
            apply_event(inst, w, hi < span ? t_now + hi : t_end, x, z);
            if (!(hi < span)) break;
            t_now += hi;
            span = t_end - t_now;
            if (!(span > 0.0)) break;
        }
    }
    return CORE_OK;
}

/* RK4 of the step h with N, then 2N equal substeps, N doubling from the max_substep count
 * until the two results agree within the tolerance: RK4's error of the 2N result is about
 * (x_2N - x_N)/15, required below tolerance * (1 + |x|) in every state. Once doubling no
 * longer shrinks that estimate fourfold (RK4 shrinks it sixteenfold), it is round-off, not
 * truncation, and the step is done. The result is the Richardson extrapolation
 * x_2N + (x_2N - x_N)/15, of fifth order. */
static CoreStatus tolerance_substeps(Instance *inst, const char *function, double t, double h,
                                     long substeps, double tolerance)
{
    const ModelInfo *mi = &model_info;
    unsigned n = mi->n_states, i;
    double *w = inst->work;
    double *x = w + mi->n_vars;
    double *k1 = x + n, *k2 = k1 + n, *k3 = k2 + n, *k4 = k3 + n, *xs = k4 + n;
    double *x0 = xs + n, *coarse = x0 + n;
    size_t bytes = sizeof(double) * n;
    double previous = INFINITY;
    long count = substeps, j;

    memcpy(x0, x, bytes);
    for (j = 0; j < count; j++) {
        rk4_substep(w, t + (double)j * (h / count), h / count, x, k1, k2, k3, k4, xs);
    }
    for (;;) {
        double worst = 0.0;
        memcpy(coarse, x, bytes);
        memcpy(x, x0, bytes);
        count *= 2;
        if ((double)count > MAX_SUBSTEPS) {
            return core_error(inst, function, "no substep meets %s = %g in the step from t = %g "
                              "(stiff?)", mi->names[mi->vr_tolerance], tolerance, t);
        }
        for (j = 0; j < count; j++) {
            rk4_substep(w, t + (double)j * (h / count), h / count, x, k1, k2, k3, k4, xs);
        }
        for (i = 0; i < n; i++) {
            double error = fabs(x[i] - coarse[i]) / (15.0 * (1.0 + fabs(x[i])));
            if (!(error <= worst)) worst = error;  /* NaN counts as too large */
        }
        if (worst <= tolerance || (worst > 0.25 * previous && isfinite(worst))) break;
        previous = worst;
    }
    for (i = 0; i < n; i++) x[i] += (x[i] - coarse[i]) / 15.0;
    return CORE_OK;
}

CoreStatus core_do_step(Instance *inst, const char *function, double t, double h)
{
    const ModelInfo *mi = &model_info;
    unsigned n = mi->n_states, i;
    double *w = inst->work;
    double *x = w + mi->n_vars;
    double *k1 = x + n, *k2 = k1 + n, *k3 = k2 + n, *k4 = k3 + n, *xs = k4 + n;
    double max_substep, ratio, dt;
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
    if (mi->vr_fixed_step < mi->n_vars) {
        double period = inst->v[mi->vr_fixed_step];
        if (!(fabs(h - period) <= 1e-9 * period)) {
            return core_error(inst, function, "doStep of %.17g s at t = %g s: this FMU steps "
                              "only by %s = %.17g s; set the host's communication step to "
                              "it", h, t, mi->names[mi->vr_fixed_step], period);
        }
        model_sample(inst->v);
    }
    if (n == 0) {
        inst->v[mi->vr_time] = t + h;
        return CORE_OK;
    }
    max_substep = inst->v[mi->vr_max_substep];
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
    if (mi->n_event_indicators > 0) {
        if (substeps_with_events(inst, function, t, substeps, dt, h)) return CORE_ERROR;
    } else if (mi->vr_tolerance < mi->n_vars && inst->v[mi->vr_tolerance] > 0.0) {
        if (tolerance_substeps(inst, function, t, h, substeps, inst->v[mi->vr_tolerance])) {
            return CORE_ERROR;
        }
    } else {
        for (j = 0; j < substeps; j++) {
            rk4_substep(w, t + (double)j * dt, dt, x, k1, k2, k3, k4, xs);
        }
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
    if (model_info.domain_error) {
        const char *why = model_info.domain_error(inst->v);
        if (why) return core_error(inst, function, "%s", why);
    }
    update_derivatives(inst);
    for (i = 0; i < model_info.n_states; i++) dx[i] = inst->v[model_info.derivative_vrs[i]];
    return CORE_OK;
}

/* Whether vr is a continuous state. */
static bool is_state(unsigned vr)
{
    unsigned i;
    for (i = 0; i < model_info.n_states; i++) {
        if (model_info.state_vrs[i] == vr) return true;
    }
    return false;
}

/* The index of the state whose derivative has value reference vr, or n_states. */
static unsigned derivative_index(unsigned vr)
{
    unsigned i;
    for (i = 0; i < model_info.n_states; i++) {
        if (model_info.derivative_vrs[i] == vr) break;
    }
    return i;
}

/* Directional derivatives of the state derivatives (and of the knowns themselves) along
 * seed, from the plant's model_directional_derivatives(): dv holds the seed at the knowns
 * and 0 elsewhere (the first n_vars of work), ddx the result (the next n_states). */
CoreStatus core_get_directional(Instance *inst, const char *function, const unsigned unknowns[],
                                size_t n_unknowns, const unsigned knowns[], size_t n_knowns,
                                const double seed[], double sensitivity[])
{
    const ModelInfo *mi = &model_info;
    double *dv = inst->work, *ddx = inst->work + mi->n_vars;
    size_t i;
    if (!mi->directional_derivatives) return core_unsupported(inst, function);
    if ((n_unknowns > 0 && (!unknowns || !sensitivity)) || (n_knowns > 0 && (!knowns || !seed)))
        return core_error(inst, function, "NULL argument");
    for (i = 0; i < n_unknowns; i++) {
        if (check_vr(inst, function, unknowns[i])) return CORE_ERROR;
    }
    for (i = 0; i < n_knowns; i++) {
        if (check_vr(inst, function, knowns[i])) return CORE_ERROR;
    }
    update_states_from_start(inst);
    memset(dv, 0, sizeof(double) * mi->n_vars);
    for (i = 0; i < n_knowns; i++) dv[knowns[i]] += seed[i];
    mi->directional_derivatives(inst->v, dv, ddx);
    for (i = 0; i < n_unknowns; i++) {
        unsigned vr = unknowns[i], state = derivative_index(vr);
        if (state < mi->n_states) {
            sensitivity[i] = ddx[state];
        } else if (is_state(vr) || mi->causality[vr] == CAUSALITY_INPUT) {
            sensitivity[i] = dv[vr];
        } else {
            return core_error(inst, function, "no directional derivative of '%s' (only of the "
                              "states' derivatives, the states and the inputs)", mi->names[vr]);
        }
    }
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

CoreStatus core_get_event_indicators(Instance *inst, const char *function, double z[],
                                     size_t nz)
{
    if (nz != model_info.n_event_indicators) {
        return core_error(inst, function, "this FMU has %u event indicators, asked for %zu",
                          model_info.n_event_indicators, nz);
    }
    if (nz == 0) return CORE_OK;
    if (!z) return core_error(inst, function, "NULL argument");
    update_states_from_start(inst);
    model_event_indicators(inst->v, z);
    return CORE_OK;
}

/* Event mode (Model Exchange): apply model_event_update when some indicator changed its
 * domain since the last event; the domains are then taken from the updated values. */
CoreStatus core_update_discrete(Instance *inst, const char *function, bool *states_changed)
{
    const ModelInfo *mi = &model_info;
    double *z = scratch_z(inst), *x0 = inst->work + mi->n_vars;
    unsigned i;
    (void)function;
    *states_changed = false;
    if (mi->n_event_indicators == 0) return CORE_OK;
    update_states_from_start(inst);
    model_event_indicators(inst->v, z);
    if (domains_changed(z, DOMAINS(inst))) {
        for (i = 0; i < mi->n_states; i++) x0[i] = inst->v[mi->state_vrs[i]];
        model_event_update(inst->v);
        for (i = 0; i < mi->n_states; i++) {
            if (inst->v[mi->state_vrs[i]] != x0[i]) *states_changed = true;
        }
        model_event_indicators(inst->v, z);
    }
    store_domains(z, DOMAINS(inst));
    return CORE_OK;
}

/* Whether some indicator is in another domain than at the last event (a step event for an
 * environment whose solver did not report the crossing, e.g. after an input jump). */
bool core_event_pending(Instance *inst)
{
    double *z = scratch_z(inst);
    if (model_info.n_event_indicators == 0) return false;
    model_event_indicators(inst->v, z);
    return domains_changed(z, DOMAINS(inst));
}

CoreStatus core_get_snapshot(Instance *inst, const char *function, void **snapshot)
{
    CoreSnapshot *s;
    if (!snapshot) return core_error(inst, function, "NULL argument");
    s = *snapshot;
    if (!s) {
        s = calloc(1, sizeof *s);
        if (!s) return core_error(inst, function, "out of memory");
        s->v = malloc(sizeof(double) * N_VALUES);
        if (!s->v) {
            free(s);
            return core_error(inst, function, "out of memory");
        }
    }
    s->mode = inst->mode;
    memcpy(s->v, inst->v, sizeof(double) * N_VALUES);
    *snapshot = s;
    return CORE_OK;
}

CoreStatus core_set_snapshot(Instance *inst, const char *function, const void *snapshot)
{
    const CoreSnapshot *s = snapshot;
    if (!s) return core_error(inst, function, "NULL FMU state");
    inst->mode = s->mode;
    memcpy(inst->v, s->v, sizeof(double) * N_VALUES);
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
