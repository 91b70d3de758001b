/* trace_metrics.c - the metrics and the verdict's window peaks of one trace, in C.
 *
 * What a run whose loop ran in C is judged by: gpi_cosim/sim/metrics.py's METRICS
 * (trace_metrics) and gpi_cosim/sim/verdict.py's tail_peaks, in their order and in
 * NumPy's arithmetic, so that the values are the same bits (NumPy's sum is pairwise:
 * pairwise_sum below is its algorithm). Python uses these only after checking, once per
 * process, that they give the same bits as its own on probe traces
 * (gpi_cosim/sim/native_metrics.py, MetricsKernel); it computes them itself otherwise,
 * and for a t that is not increasing (the loop's t_k = t0 + k h always is), where
 * numpy.searchsorted's answer depends on its own search.
 * Build with -ffp-contract=off, as the loop.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>

/* The metric keys in the order trace_metrics writes them: METRIC_KEYS of metrics.py. */
const char *const trace_metric_keys =
    "iae ise itae max_abs_error final_abs_error peak_abs_control rms_control";

/* NumPy's pairwise sum of a[0] ... a[n - 1] (8 accumulators in blocks of up to 128). */
static double pairwise_sum(const double *a, int64_t n) {
    if (n < 8) {
        double sum = 0.0;
        for (int64_t i = 0; i < n; i++) sum += a[i];
        return sum;
    }
    if (n <= 128) {
        double r[8];
        int64_t i;
        for (int j = 0; j < 8; j++) r[j] = a[j];
        for (i = 8; i < n - n % 8; i += 8)
            for (int j = 0; j < 8; j++) r[j] += a[i + j];
        double sum = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for (; i < n; i++) sum += a[i];
        return sum;
    }
    int64_t half = n / 2;
    half -= half % 8;
    return pairwise_sum(a, half) + pairwise_sum(a + half, n - half);
}

/* NumPy's sum of a[0] ... a[n - 1]: from add's identity, +0.0 (so -0.0 terms sum to
 * +0.0), the pairwise sum of the whole array (NumPy 2.3 on, block 0), or of each `block`
 * terms in turn, added one after the other (before 2.3: its 8192-double buffer). */
static double numpy_sum(const double *a, int64_t n, int64_t block) {
    if (block <= 0) return 0.0 + pairwise_sum(a, n);
    double sum = 0.0;
    for (int64_t start = 0; start < n; start += block)
        sum += pairwise_sum(a + start, n - start < block ? n - start : block);
    return sum;
}

/* max |x[i]| over [from, to), NaN if any is (as numpy's max); to > from. */
static double peak_abs(const double *x, int64_t from, int64_t to) {
    double peak = fabs(x[from]);
    for (int64_t i = from + 1; i < to && !isnan(peak); i++) {
        double value = fabs(x[i]);
        if (value > peak || isnan(value)) peak = value;
    }
    return peak;
}

/* numpy.searchsorted(t[:n], value, side="right") of a non-decreasing t. */
static int64_t after(const double *t, int64_t n, double value) {
    int64_t low = 0, high = n;
    while (low < high) {
        int64_t middle = low + (high - low) / 2;
        if (t[middle] <= value) low = middle + 1; else high = middle;
    }
    return low;
}

/* The n >= 1 samples' metrics, out[0 ... 6] in trace_metric_keys' order, then
 * tail_peaks(t, e, window) in out[7] (last) and out[8] (previous); 0, -1 without
 * memory, or 1 (nothing computed) if t decreases somewhere or holds a NaN. Each
 * integral is metrics.trapezoid's: NumPy's sum of the terms dt (y[i+1] + y[i]) / 2
 * (a halving is exact: * 0.5 rounds as / 2.0 does). */
int64_t trace_metrics(const double *t, const double *e, const double *u, int64_t n,
                      double window, int64_t block, double *out) {
    int64_t m = n - 1;
    double *terms = malloc(4 * (size_t)(m > 0 ? m : 1) * sizeof(double));
    if (terms == NULL) return -1;
    double *iae = terms, *ise = terms + m, *itae = terms + 2 * m, *u2 = terms + 3 * m;
    double span = t[m] - t[0];
    for (int64_t i = 0; i < m; i++) {
        double dt = t[i + 1] - t[i], a = fabs(e[i]), b = fabs(e[i + 1]);
        if (!(dt >= 0.0)) {
            free(terms);
            return 1;
        }
        iae[i] = dt * (b + a) * 0.5;
        ise[i] = dt * (e[i + 1] * e[i + 1] + e[i] * e[i]) * 0.5;
        itae[i] = dt * ((t[i + 1] - t[0]) * b + (t[i] - t[0]) * a) * 0.5;
        u2[i] = dt * (u[i + 1] * u[i + 1] + u[i] * u[i]) * 0.5;
    }
    out[0] = numpy_sum(iae, m, block);
    out[1] = numpy_sum(ise, m, block);
    out[2] = numpy_sum(itae, m, block);
    out[3] = peak_abs(e, 0, n);
    out[4] = fabs(e[m]);
    out[5] = peak_abs(u, 0, n);
    out[6] = span == 0.0 ? fabs(u[m]) : sqrt(numpy_sum(u2, m, block) / span);
    free(terms);
    double width = window * span;
    int64_t last = after(t, n, t[m] - width), previous = after(t, n, t[m] - 2 * width);
    if (last == n || previous == last) {
        out[7] = out[8] = NAN;
    } else {
        out[7] = peak_abs(e, last, n);
        out[8] = peak_abs(e, previous, last);
    }
    return 0;
}
