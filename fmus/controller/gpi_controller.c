/* gpi_controller.c - one sample of the gpi-cosim controllers (see gpi_controller.h).
 *
 * Every function names its Python twin; the operations and their order are the twin's, so
 * that the two agree to round-off (the FMU is compiled with -ffp-contract=off: no fused
 * multiply-adds the Python arithmetic does not do). */
#include <complex.h>
#include <math.h>
#include <string.h>

#include "gpi_controller.h"

#define N_MAX GPI_MAX_CHAIN
typedef double Jets[N_MAX][N_MAX + 1];

static double factorial(int k)
{
    double f = 1.0;
    int i;
    for (i = 2; i <= k; i++) f *= (double)i;
    return f;
}

/* structural.interpolant_weights */
static void interpolant_weights(int q, GpiRule rule, double w[3])
{
    if (rule == GPI_RULE_TRAPEZOID) {
        w[0] = 0.0;
        w[1] = (double)q / (double)(q + 1);
        w[2] = 1.0 / (double)(q + 1);
    } else if (rule != GPI_RULE_QUADRATIC) {
        w[0] = 0.0;
        w[1] = 1.0;
        w[2] = 0.0;
    } else {
        double moment[3];
        int j;
        for (j = 0; j < 3; j++) moment[j] = factorial(q) * factorial(j) / factorial(q + j);
        w[0] = (moment[2] - moment[1]) / 2.0;
        w[1] = moment[0] - moment[2];
        w[2] = (moment[2] + moment[1]) / 2.0;
    }
}

/* structural.time_derivative: D^order phi(y(t)) by Faa di Bruno */
static double time_derivative(const double *jet, const double *rates, int order)
{
    double bell[N_MAX + 1][N_MAX + 1];
    double sum = 0.0;
    int a, r, i;
    if (order == 0) return jet[0];
    if (order == 1) return jet[1] * rates[0];
    bell[0][0] = 1.0;
    for (a = 1; a <= order; a++) {
        bell[a][0] = 0.0;
        for (r = 1; r <= a; r++) {
            double s = 0.0;
            double comb = 1.0; /* C(a-1, i-1), i = 1 */
            for (i = 1; i <= a - r + 1; i++) {
                s += comb * rates[i - 1] * bell[a - i][r - 1];
                comb = comb * (double)(a - i) / (double)i;
            }
            bell[a][r] = s;
        }
    }
    for (r = 1; r <= order; r++) sum += jet[r] * bell[order][r];
    return sum;
}

/* structural.derivatives / Chain.rates: (y', ..., y^(n-1)) from the chain */
static void chain_rates(int n, const double *zeta, Jets jets, double *rates)
{
    int i, r;
    for (i = 1; i < n; i++) {
        double value = zeta[i] + jets[n - i][0];
        for (r = 1; r < i; r++) value += time_derivative(jets[n - r], rates, i - r);
        rates[i - 1] = value;
    }
}

/* structural.state_from: the chain whose derivatives are `rates` at angle y */
static void state_from(int n, double y, const double *rates, Jets jets, double *zeta)
{
    int i, r;
    zeta[0] = y;
    for (i = 1; i < n; i++) {
        double sum = 0.0;
        for (r = 1; r <= i; r++) sum += time_derivative(jets[n - r], rates, i - r);
        zeta[i] = rates[i - 1] - sum;
    }
}

/* Chain.advance: state i of `states` driven by f[i] (older, before, after the sample) and,
 * on the last state, by b_input held; states below `first` unchanged. older == NULL is the
 * first sample of a run (the quadratic rule then takes the linear one). */
static void chain_advance(int states, int first, GpiRule rule, double h, const double *zeta,
                          const double *older, const double *before, const double *after,
                          double b_input, double *out)
{
    double power[N_MAX + 1], w[N_MAX + 1][3];
    const double *f[3];
    int i, r, q;
    if (older == NULL) {
        older = before;
        if (rule == GPI_RULE_QUADRATIC) rule = GPI_RULE_TRAPEZOID;
    }
    f[0] = older;
    f[1] = before;
    f[2] = after;
    for (q = 0; q <= states; q++) {
        power[q] = pow(h, (double)q) / factorial(q);
        interpolant_weights(q, rule, w[q]);
    }
    for (i = 0; i < states; i++) {
        int last = states - 1 - i;
        double row = zeta[i];
        if (i < first) {
            out[i] = zeta[i];
            continue;
        }
        if (rule == GPI_RULE_EULER) {
            out[i] = zeta[i] + h * (before[i] + (i < states - 1 ? zeta[i + 1] : b_input));
            continue;
        }
        for (r = 0; r <= last; r++) {
            double driven = 0.0;
            bool any = false;
            int s;
            if (r) row += power[r] * zeta[i + r];
            for (s = 0; s < 3; s++) {
                double term;
                if (w[r + 1][s] == 0.0) continue;
                term = w[r + 1][s] * f[s][i + r];
                driven = any ? driven + term : term;
                any = true;
            }
            row += power[r + 1] * (r == last ? b_input + driven : driven);
        }
        out[i] = row;
    }
}

/* linearizing.integrate_errors */
static void integrate_errors(int m, double *integrals, double e_previous, double e_now,
                             double h, bool trapezoid)
{
    double lower_previous = e_previous, lower_now = e_now;
    int j;
    for (j = 0; j < m; j++) {
        double value = integrals[j];
        double next = trapezoid ? value + 0.5 * h * (lower_previous + lower_now)
                                : value + h * lower_previous;
        integrals[j] = next;
        lower_previous = value;
        lower_now = next;
    }
}

/* linearizing.linearizing_input */
static double linearizing_input(int n, double y, const double *rates, const double *reference,
                                double xi, Jets jets, const double *gains, double b)
{
    double v = reference[n];
    int i, k;
    for (i = 0; i < n - 1; i++) v -= gains[i] * (rates[n - 2 - i] - reference[n - 1 - i]);
    v -= gains[n - 1] * (y - reference[0]);
    v += xi;
    v -= jets[0][0];
    if (n > 1) {
        v -= jets[1][1] * rates[0];
        for (k = 2; k < n; k++) v -= time_derivative(jets[k], rates, k);
    }
    return v / b;
}

/* trajectory.smooth_step and SmoothStep.evaluate, at one time */
static void smooth_step(const GpiConfig *c, const double *shape, double t, double *reference)
{
    double initial = shape[0], final = shape[1], t_start = shape[2], t_end = shape[3];
    double duration = t_end - t_start, span = final - initial;
    double s = (t - t_start) / duration, rate[GPI_MAX_REFERENCE_ORDER + 1];
    int j, i, order = c->order;
    double s2, s3, s4, rest, rest4;
    s = s < 0.0 ? 0.0 : (s > 1.0 ? 1.0 : s);
    s2 = s * s;
    rest = 1 - s;
    s3 = s2 * s;
    s4 = s2 * s2;
    rest4 = (rest * rest) * (rest * rest);
    rate[0] = s4 * s * (252 + s * (-1050 + s * (1800 + s * (-1575 + s * (700 - 126 * s)))));
    rate[1] = 1260 * s4 * (rest4 * rest) / duration;
    rate[2] = 1260 * s3 * rest4 * (4 - 9 * s) / pow(duration, 2.0);
    for (j = 3; j <= order; j++) {
        const double *d = c->step_derivatives[j];
        int top = 10 - j;
        double value = d[top] + s * 0;
        for (i = top - 1; i >= 0; i--) value = d[i] + value * s;
        rate[j] = (s > 0.0 && s < 1.0 ? value : 0.0) / pow(duration, (double)j);
    }
    reference[0] = initial + span * rate[0];
    for (j = 1; j <= order; j++) reference[j] = span * rate[j];
}

/* observer.observer_gain (Ackermann) for the poles exp(p h) of the continuous poles p */
static void observer_gain(int states, double h, const double *poles, double *gain)
{
    double A[N_MAX][N_MAX], power[N_MAX][N_MAX], next[N_MAX][N_MAX], chi[N_MAX][N_MAX];
    double O[N_MAX][N_MAX + 1], x[N_MAX], coefficient[N_MAX + 1];
    double complex poly[N_MAX + 1];
    int i, j, k, d;
    for (i = 0; i < states; i++) {
        for (j = 0; j < states; j++) {
            A[i][j] = j >= i ? pow(h, (double)(j - i)) / factorial(j - i) : 0.0;
        }
    }
    poly[0] = 1.0;
    for (k = 0; k < states; k++) {
        double complex z = cexp((poles[k] + I * poles[states + k]) * h);
        poly[k + 1] = 0.0;
        for (j = k + 1; j >= 1; j--) poly[j] = poly[j] - z * poly[j - 1];
    }
    for (j = 0; j <= states; j++) coefficient[j] = creal(poly[j]);
    /* chi(A) = sum_j coefficient[j] A^(states - j), by Horner */
    memset(chi, 0, sizeof chi);
    for (d = 0; d <= states; d++) {
        for (i = 0; i < states; i++) {
            for (j = 0; j < states; j++) {
                double s = 0.0;
                for (k = 0; k < states; k++) s += chi[i][k] * A[k][j];
                next[i][j] = s + (i == j ? coefficient[d] : 0.0);
            }
        }
        memcpy(chi, next, sizeof chi);
    }
    /* the observability matrix (rows C A^k) augmented with e_n, solved by elimination */
    for (j = 0; j < states; j++) power[0][j] = j == 0 ? 1.0 : 0.0;
    for (k = 1; k < states; k++) {
        for (j = 0; j < states; j++) {
            double s = 0.0;
            for (i = 0; i < states; i++) s += power[k - 1][i] * A[i][j];
            power[k][j] = s;
        }
    }
    for (k = 0; k < states; k++) {
        for (j = 0; j < states; j++) O[k][j] = power[k][j];
        O[k][states] = k == states - 1 ? 1.0 : 0.0;
    }
    for (k = 0; k < states; k++) {
        int pivot = k;
        for (i = k + 1; i < states; i++) if (fabs(O[i][k]) > fabs(O[pivot][k])) pivot = i;
        for (j = 0; j <= states; j++) {
            double swap = O[k][j];
            O[k][j] = O[pivot][j];
            O[pivot][j] = swap;
        }
        for (i = k + 1; i < states; i++) {
            double factor = O[i][k] / O[k][k];
            for (j = k; j <= states; j++) O[i][j] -= factor * O[k][j];
        }
    }
    for (k = states - 1; k >= 0; k--) {
        double s = O[k][states];
        for (j = k + 1; j < states; j++) s -= O[k][j] * x[j];
        x[k] = s / O[k][k];
    }
    for (i = 0; i < states; i++) {
        double s = 0.0;
        for (j = 0; j < states; j++) s += chi[i][j] * x[j];
        gain[i] = s;
    }
}

/* The forcing of the chain's states from phi_k(y) = jets[k][0]: GPI and the observer drive
 * state i by phi_{n-1-i}; the GPI observer's extended chain (gpi_observer._extended) drives
 * its p disturbance states by nothing and state n-1 by phi_0 + b u. */
static void forcing(const GpiConfig *c, const double *phi, double b_input, double *f)
{
    int n = c->order, p = c->disturbance_order, states = c->memory.chain, i;
    for (i = 0; i < states; i++) {
        int q = states - 1 - i;
        if (c->kind != GPI_KIND_GPI_OBSERVER) f[i] = phi[n - 1 - i];
        else f[i] = q < p ? 0.0 : (q == p ? phi[0] + b_input : phi[q - p]);
    }
}

/* The estimates (y', ..., y^(n-1)) of each kind (the _rates of the Python classes), with
 * the chain's next state in `next`. */
static void estimates(const GpiConfig *c, const double *v, const double *mem,
                      double *next, double y, Jets jets, double *rates)
{
    const GpiMemory *l = &c->memory;
    int n = c->order, states = l->chain, steps = (int)mem[l->steps], i;
    double h = v[c->vr_period], phi[N_MAX], f_older[N_MAX], f_before[N_MAX], f_after[N_MAX];
    double *zeta = next + l->zeta;
    bool observer = c->kind == GPI_KIND_OBSERVER || c->kind == GPI_KIND_GPI_OBSERVER;
    for (i = 0; i < n; i++) phi[i] = jets[i][0];
    if (c->kind == GPI_KIND_MEASURED_VELOCITY) {
        for (i = 0; i < n - 1; i++) {
            rates[i] = v[c->vr_derivatives + i] * c->derivative_scale[i] +
                       c->derivative_offset[i];
        }
        return;
    }
    if (c->kind == GPI_KIND_BACKWARD_DIFFERENCE) {
        double *history = next + l->history, differences[N_MAX];
        int count = steps + 1 < n ? steps + 1 : n, size = count, k;
        for (i = count - 1; i >= 1; i--) history[i] = mem[l->history + i - 1];
        history[0] = y;
        for (i = 0; i < count; i++) differences[i] = history[i];
        for (i = 1; i < n; i++) {
            if (size < 2) {
                rates[i - 1] = 0.0;
                continue;
            }
            for (k = 0; k + 1 < size; k++) differences[k] = differences[k] - differences[k + 1];
            size--;
            rates[i - 1] = differences[0] / pow(h, (double)i);
        }
        return;
    }
    if (steps) {
        double b_input = c->b * mem[l->applied];
        double chain_input = c->kind == GPI_KIND_GPI_OBSERVER ? 0.0 : b_input;
        forcing(c, mem + l->phi_before, b_input, f_before);
        forcing(c, phi, b_input, f_after);
        forcing(c, mem + l->phi_older, b_input, f_older);
        chain_advance(states, c->kind == GPI_KIND_GPI ? 1 : 0, c->rule, h, mem + l->zeta,
                      steps >= 2 ? f_older : NULL, f_before, f_after, chain_input, zeta);
        if (observer) {
            double innovation = mem[l->y_previous] - mem[l->zeta];
            for (i = 0; i < states; i++) zeta[i] = zeta[i] + mem[l->observer_gain + i] * innovation;
        }
        for (i = 0; i < n; i++) next[l->phi_older + i] = mem[l->phi_before + i];
    } else if (c->kind == GPI_KIND_GPI) {
        zeta[0] = y;
        for (i = 1; i < n; i++) zeta[i] = -jets[n - i][0];
    } else {
        double start[N_MAX];
        for (i = 0; i < n - 1; i++) start[i] = 0.0;
        if (c->kind == GPI_KIND_OBSERVER && n > 1) start[0] = c->observer_initial_velocity;
        state_from(n, y, start, jets, zeta);
        for (i = n; i < states; i++) zeta[i] = 0.0;
        observer_gain(states, h, v + c->vr_poles, next + l->observer_gain);
    }
    for (i = 0; i < n; i++) next[l->phi_before + i] = phi[i];
    chain_rates(n, zeta, jets, rates);
}

/* Controller.step and LinearizingController._command */
void gpi_sample(const GpiConfig *c, const double *v, double *next, double outputs[3])
{
    const GpiMemory *l = &c->memory;
    const double *mem = v + c->vr_memory;
    Jets jets;
    double reference[N_MAX + 1]; /* y*, ..., y*^(n), n <= N_MAX */
    double rates[N_MAX], h = v[c->vr_period], xi = 0.0, command, clipped, low, high, y, e;
    int n = c->order, m = c->gain_count - n, steps = (int)mem[l->steps], i;
    double t = steps ? mem[l->start_time] + h * (double)steps : v[c->vr_time];

    memcpy(next, mem, sizeof(double) * (size_t)l->size);
    if (!steps) next[l->start_time] = t;
    y = v[c->vr_y] * c->y_scale + c->y_offset;
    if (c->external_reference) {
        for (i = 0; i <= n; i++) reference[i] = v[c->vr_reference + i];
    } else {
        smooth_step(c, v + c->vr_reference_shape, t, reference);
    }
    memset(jets, 0, sizeof jets);
    c->terms(y, jets);
    e = y - reference[0];
    estimates(c, v, mem, next, y, jets, rates);
    if (steps && mem[l->saturated] == 0.0) {
        integrate_errors(m, next + l->integrals, mem[l->e_previous], e, h, c->trapezoid_errors);
    }
    next[l->y_previous] = y;
    next[l->e_previous] = e;
    for (i = 0; i < m; i++) xi -= v[c->vr_gains + n + i] * next[l->integrals + i];
    command = linearizing_input(n, y, rates, reference, xi, jets, v + c->vr_gains, c->b);
    outputs[2] = 0.0;
    if (c->kind == GPI_KIND_GPI_OBSERVER) {
        outputs[2] = next[l->zeta + n];
        command = command - outputs[2] / c->b;
    }
    low = v[c->vr_limit_low];
    high = v[c->vr_limit_high];
    clipped = command < low ? low : (command > high ? high : command);
    next[l->saturated] = clipped != command ? 1.0 : 0.0;
    if (c->delay) {
        double pending = mem[l->pending];
        next[l->pending] = clipped;
        clipped = pending;
    }
    next[l->applied] = clipped;
    next[l->steps] = (double)(steps + 1);
    outputs[0] = clipped * c->u_gain + c->u_shift;
    outputs[1] = n > 1 ? rates[0] : 0.0;
}
