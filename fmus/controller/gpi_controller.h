/* gpi_controller.h - the sampled controllers of gpi_cosim.control, in C, for exported
 * controller FMUs (`gpi-cosim export`).
 *
 * One sample is a pure function of the controller's memory (discrete locals of the FMU's
 * value array) and its inputs: gpi_sample() writes the next memory and the outputs, and the
 * generated model.c calls it from model_outputs() (the outputs at the current
 * communication point, the memory unchanged) and from model_sample() (the sample taken,
 * the memory committed). Every formula follows its Python twin operation by operation
 * (control/structural.py, linearizing.py, gpi.py, observer.py, gpi_observer.py,
 * baselines.py, base.py and trajectory.py), so that the FMU and the Python controller
 * give the same loop to round-off. Nothing here is edited per export: model.c supplies a
 * GpiConfig (the kind, the order, the value references) and the nominal model's terms.
 */
#ifndef GPI_CONTROLLER_H
#define GPI_CONTROLLER_H

#include <stdbool.h>

/* The largest chain (n + p states of an extended observer) and the built-in reference's
 * highest derivative. */
#define GPI_MAX_CHAIN 10
#define GPI_MAX_REFERENCE_ORDER 4

typedef enum {
    GPI_KIND_GPI, GPI_KIND_MEASURED_VELOCITY, GPI_KIND_BACKWARD_DIFFERENCE, GPI_KIND_OBSERVER,
    GPI_KIND_GPI_OBSERVER
} GpiKind;

typedef enum { GPI_RULE_TRAPEZOID, GPI_RULE_QUADRATIC, GPI_RULE_HOLD, GPI_RULE_EULER } GpiRule;

/* jets[k][j] = d^j phi_k / dy^j at y, k < n, j <= k (models/base.py: terms(y)). */
typedef void (*GpiTerms)(double y, double jets[][GPI_MAX_CHAIN + 1]);

/* Where each part of the memory lies, as offsets from the first discrete local (the
 * declaration of gpi_cosim/export/declaration.py: memory_layout, the one source). */
typedef struct {
    unsigned steps, applied, saturated, pending, y_previous, e_previous, start_time;
    unsigned integrals, zeta, phi_before, phi_older, history, observer_gain, size;
    int chain;                /* states of the chain: n, n + p (gpi_observer), 0 (baselines) */
} GpiMemory;

typedef struct {
    GpiKind kind;
    int order;               /* n */
    int disturbance_order;   /* p of the GPI observer, else 0 */
    int gain_count;          /* n + m */
    GpiRule rule;            /* how the chain integrates the functions of y */
    bool trapezoid_errors;   /* error integrals by the trapezoid rule (else forward Euler) */
    int delay;               /* computation delay [samples], 0 or 1 */
    double b;                /* input gain [rad/s^n per input unit] */
    GpiTerms terms;
    double observer_initial_velocity; /* the observer's first velocity estimate [rad/s] */
    /* value references: */
    unsigned vr_time, vr_y, vr_derivatives, vr_reference;
    unsigned vr_gains, vr_limit_low, vr_limit_high, vr_period;
    unsigned vr_reference_shape;  /* initial, final, t_start, t_end of the smooth step */
    unsigned vr_poles;            /* real part then imaginary part of each observer pole */
    unsigned vr_memory;           /* the first discrete local of the memory */
    GpiMemory memory;
    bool external_reference;      /* y*, ..., y*^(n) are inputs at vr_reference */
    /* unit conversions of the plant's signals: value_SI = scale * value + offset */
    double y_scale, y_offset;
    double derivative_scale[GPI_MAX_CHAIN], derivative_offset[GPI_MAX_CHAIN];
    double u_gain, u_shift;       /* plant input = u_gain * u_SI + u_shift */
    /* the smooth step's derivative polynomials above the second, lowest power first */
    double step_derivatives[GPI_MAX_REFERENCE_ORDER + 1][11];
} GpiConfig;

/* One sample at the communication point of v: reads the committed memory and the inputs of
 * v, writes the memory after this sample into `next` (memory.size doubles) and the
 * outputs into `outputs` (u in the plant's unit, the velocity estimate [rad/s], the
 * disturbance estimate [rad/s^n]). */
void gpi_sample(const GpiConfig *config, const double *v, double *next, double outputs[3]);

#endif /* GPI_CONTROLLER_H */
