/* fmi_core.h - the FMI-version-independent core shared by every plant FMU.
 *
 * A plant supplies two things (see fmus/<Plant>/):
 *   - model_gen.c/.h, generated from model.toml by gpi_cosim/fmi/build/codegen.py, which defines
 *     `model_info` (variable tables) and the VR_* value-reference constants;
 *   - model.c, which defines model_derivatives() (the equations only) and, for a plant
 *     declaring `event_indicators` in model.toml, model_event_indicators() and
 *     model_event_update() (state events; without events model_gen.c supplies no-ops), and,
 *     for a plant declaring `computed = true` variables, model_outputs(), and, for a sampled
 *     model (`model.fixed_step`: a discrete controller), model_sample(); and two optional
 *     hooks a plant declares in model.toml's [model] table (model_gen.c points model_info
 *     at them, NULL otherwise): `directional_derivatives = true` for
 *     model_directional_derivatives(), `domain_check = true` for model_domain_error().
 * The FMI 2.0 (fmi2.c) and FMI 3.0 (fmi3.c) entry points are thin adapters over this core.
 * Nothing here is edited per plant.
 */
#ifndef FMI_CORE_H
#define FMI_CORE_H

#include <stdbool.h>
#include <stddef.h>

typedef enum { CORE_OK = 0, CORE_WARNING = 1, CORE_DISCARD = 2, CORE_ERROR = 3, CORE_FATAL = 4 } CoreStatus;

typedef enum {
    CAUSALITY_INDEPENDENT, CAUSALITY_PARAMETER, CAUSALITY_CALCULATED_PARAMETER,
    CAUSALITY_INPUT, CAUSALITY_OUTPUT, CAUSALITY_LOCAL
} Causality;

typedef enum {
    VARIABILITY_CONSTANT, VARIABILITY_FIXED, VARIABILITY_TUNABLE,
    VARIABILITY_DISCRETE, VARIABILITY_CONTINUOUS
} Variability;

typedef enum {
    MODE_INSTANTIATED, MODE_INITIALIZATION, MODE_STEP, MODE_EVENT, MODE_CONTINUOUS_TIME,
    MODE_TERMINATED
} Mode;

/* The generated description of one plant (model_gen.c). All VRs index `start` etc. */
typedef struct {
    const char *name;              /* model identifier */
    const char *token;             /* GUID / instantiation token */
    unsigned n_vars;               /* value references are 0 .. n_vars-1 */
    unsigned n_states;
    const double *start;           /* start value of every variable (0 when none) */
    const unsigned char *causality;   /* Causality of every variable */
    const unsigned char *variability; /* Variability of every variable */
    const char *const *names;      /* variable names, for log messages */
    const unsigned *state_vrs;     /* VR of each continuous state */
    const unsigned *derivative_vrs;/* VR of der(state) */
    const unsigned *state_start_vrs; /* VR of the parameter holding each state's initial value */
    unsigned vr_time;
    unsigned vr_max_substep;       /* fixed parameter: largest RK4 substep [s] */
    unsigned vr_tolerance;         /* fixed parameter: error per doStep; n_vars: none */
    unsigned vr_fixed_step;        /* fixed parameter: the only doStep size [s]; n_vars: none */
    bool has_cs, has_me, can_reset;
    unsigned n_event_indicators;   /* number of event indicators z[] (0: no state events) */
    const unsigned *event_indicator_vrs; /* VR of the local variable mirroring each z[i] */
    /* Optional: ddx = (∂dx/∂v) dv, the directional derivative of the state derivatives
     * along a seed dv over every variable (0 but at the knowns); NULL: not provided. */
    void (*directional_derivatives)(const double *v, const double *dv, double *ddx);
    /* Optional: NULL where the derivatives are defined at v, else why not (a message);
     * fmiXGetDerivatives then returns an error. NULL: defined everywhere. */
    const char *(*domain_error)(const double *v);
} ModelInfo;

extern const ModelInfo model_info;

/* Supplied by the plant's model.c: dx[i] = d/dt of state i, from the value array v. */
void model_derivatives(const double *v, double *dx);

/* State events. z[i] from the value array v; an event happens when some z[i] changes its
 * domain (z > 0 versus z <= 0) since the last event. model_event_update() is the discrete
 * reaction at such an event: it may change states and discrete locals in v. */
void model_event_indicators(const double *v, double *z);
void model_event_update(double *v);

/* Outputs and locals declared `computed = true`: written into v from the states and the
 * derivatives (v[VR_der_<state>] is current), before any value is read. Without such
 * variables model_gen.c supplies a no-op. */
void model_outputs(double *v);

/* A sampled model (model.fixed_step): take the sample of the communication point v[vr_time],
 * from the inputs set there, into its discrete locals; called by every doStep, whose size
 * the core has checked against the fixed step, before the time advances. Plants get a
 * no-op from model_gen.c. */
void model_sample(double *v);

/* The optional hooks (see ModelInfo): defined by the plants that declare them. */
void model_directional_derivatives(const double *v, const double *dv, double *ddx);
const char *model_domain_error(const double *v);

struct Instance;
typedef void (*CoreLogger)(const struct Instance *inst, CoreStatus status,
                           const char *category, const char *message);

typedef struct Instance {
    char *name;
    Mode mode;
    bool is_cs;
    bool logging_on;
    double *v;        /* value of every variable, indexed by VR; then, one per event
                         indicator, its domain at the last event (1: z > 0, 0: z <= 0) */
    double *work;     /* scratch: value copy + RK4 stages */
    CoreLogger logger;
} Instance;

/* Snapshot for Get/SetFMUstate. */
typedef struct {
    Mode mode;
    double *v;
} CoreSnapshot;

bool core_init(Instance *inst, const char *name, bool is_cs, bool logging_on, CoreLogger logger);
void core_release(Instance *inst);
void core_log(const Instance *inst, CoreStatus status, const char *category, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 4, 5)))
#endif
    ;
CoreStatus core_error(const Instance *inst, const char *function, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;
CoreStatus core_check_token(const Instance *inst, const char *token);
CoreStatus core_require_mode(const Instance *inst, const char *function, unsigned allowed_modes);
#define MODE_BIT(m) (1u << (m))
#define ANY_MODE 0xFFFFu

CoreStatus core_enter_initialization(Instance *inst, const char *function, double start_time);
CoreStatus core_exit_initialization(Instance *inst, const char *function);
CoreStatus core_terminate(Instance *inst, const char *function);
CoreStatus core_reset(Instance *inst, const char *function);

CoreStatus core_get_real(Instance *inst, const char *function, const unsigned vr[], size_t nvr,
                         double values[]);
CoreStatus core_set_real(Instance *inst, const char *function, const unsigned vr[], size_t nvr,
                         const double values[]);
CoreStatus core_do_step(Instance *inst, const char *function, double t, double h);

CoreStatus core_set_time(Instance *inst, const char *function, double t);
CoreStatus core_set_states(Instance *inst, const char *function, const double x[], size_t nx);
CoreStatus core_get_states(Instance *inst, const char *function, double x[], size_t nx);
CoreStatus core_get_derivatives(Instance *inst, const char *function, double dx[], size_t nx);
CoreStatus core_get_directional(Instance *inst, const char *function, const unsigned unknowns[],
                                size_t n_unknowns, const unsigned knowns[], size_t n_knowns,
                                const double seed[], double sensitivity[]);
CoreStatus core_get_nominals(Instance *inst, const char *function, double x[], size_t nx);
CoreStatus core_get_event_indicators(Instance *inst, const char *function, double z[],
                                     size_t nz);
CoreStatus core_update_discrete(Instance *inst, const char *function, bool *states_changed);
bool core_event_pending(Instance *inst);

CoreStatus core_get_snapshot(Instance *inst, const char *function, void **snapshot);
CoreStatus core_set_snapshot(Instance *inst, const char *function, const void *snapshot);
CoreStatus core_free_snapshot(Instance *inst, const char *function, void **snapshot);

CoreStatus core_unsupported(const Instance *inst, const char *function);

#endif /* FMI_CORE_H */
