/* me_stepper.c - a Model Exchange FMU integrated between communication points by CVODE,
 * called from C: the native engine's plant for ME (gpi_cosim/sim/native.py).
 *
 * The FMU's own functions are called directly: set time, set the continuous states, get
 * their derivatives. Several FMUs (the coupled Model Exchange components of a system,
 * system.c) integrate as one ODE: their states are one vector, and at every right-hand
 * side the connections among them are applied (the stepper's feed) after the states are
 * set, before the derivatives are got. CVODE comes from the SUNDIALS 7 libraries that fmpy ships, loaded by
 * fmpy before this one; its few functions are declared here from SUNDIALS 7's headers.
 * Its tolerances are plant.tolerance's, as the Python path's: relative tolerance rtol,
 * absolute tolerance rtol times each state's nominal value.
 *
 * The method suits a sampled loop's plant, which restarts at every sample:
 * - Adams-Moulton with fixed-point iteration while the plant is not stiff. A restart costs
 *   it fewer right-hand sides than BDF's (no difference Jacobian, higher orders), and the
 *   mechanical plants here are not stiff.
 * - BDF with dense Newton (fmpy's method) from the first communication step on which the
 *   fixed-point iteration failed to converge more than STIFF_FAILURES times, the sign of a
 *   stiff plant (a fast current, a stiff spring). A step that CVODE could not finish with
 *   Adams is redone with BDF from its start. BDF then stays for the run.
 *
 * The integrator stays warm across communication points while the inputs hold: it is
 * re-initialized only when an input was written with a new value, after an event, or
 * when the caller marks it (a parameter jump), as CVODE's documentation advises for
 * piecewise-constant inputs. CVODE does not step past the next time an input may jump
 * (its stop time, given by the caller), so no work is thrown away at a restart.
 *
 * Events, as fmpy's path handles them (gpi_cosim/fmi/adapters.py): CVODE locates the
 * zero crossings of a single FMU's event indicators (its root finding); a time event
 * the FMU schedules ends the integration there; a completed integrator step may ask for
 * event mode. Each is followed by the event iteration (event mode, the discrete states to
 * a fixed point, which also gives the next time event, continuous-time mode) and a
 * restart. With event indicators, an input that jumps is an event too: the iteration
 * runs before the restart, as fmpy's path does at every step.
 */
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <math.h>
#include <stdlib.h>

/* --- SUNDIALS 7 (sundials_types.h, nvector_serial.h, cvode.h, ...) ------------------- */
typedef double sunrealtype;
typedef int64_t sunindextype;
typedef int SUNComm;
typedef struct SUNContext_ *SUNContext;
typedef struct _generic_N_Vector *N_Vector;
typedef struct _generic_SUNMatrix *SUNMatrix;
typedef struct _generic_SUNLinearSolver *SUNLinearSolver;
typedef struct _generic_SUNNonlinearSolver *SUNNonlinearSolver;
typedef int (*CVRhsFn)(sunrealtype t, N_Vector y, N_Vector ydot, void *user_data);
typedef int (*CVRootFn)(sunrealtype t, N_Vector y, sunrealtype *gout, void *user_data);
int SUNContext_Create(SUNComm comm, SUNContext *context);
int SUNContext_Free(SUNContext *context);
N_Vector N_VNew_Serial(sunindextype length, SUNContext context);
int N_VEnableFusedOps_Serial(N_Vector v, int enable);
void N_VDestroy(N_Vector v);
sunrealtype *N_VGetArrayPointer(N_Vector v);
SUNMatrix SUNDenseMatrix(sunindextype rows, sunindextype columns, SUNContext context);
void SUNMatDestroy(SUNMatrix matrix);
SUNLinearSolver SUNLinSol_Dense(N_Vector y, SUNMatrix matrix, SUNContext context);
int SUNLinSolFree(SUNLinearSolver solver);
SUNNonlinearSolver SUNNonlinSol_FixedPoint(N_Vector y, int accelerated, SUNContext context);
int SUNNonlinSolFree(SUNNonlinearSolver solver);
void *CVodeCreate(int lmm, SUNContext context);
int CVodeInit(void *memory, CVRhsFn f, sunrealtype t0, N_Vector y0);
int CVodeReInit(void *memory, sunrealtype t0, N_Vector y0);
int CVodeSVtolerances(void *memory, sunrealtype reltol, N_Vector abstol);
int CVodeSetLinearSolver(void *memory, SUNLinearSolver solver, SUNMatrix matrix);
int CVodeSetNonlinearSolver(void *memory, SUNNonlinearSolver solver);
int CVodeSetStopTime(void *memory, sunrealtype stop);
int CVodeGetNumNonlinSolvConvFails(void *memory, long *failures);
int CVodeSetUserData(void *memory, void *user_data);
int CVodeRootInit(void *memory, int functions, CVRootFn g);
int CVodeSetNoInactiveRootWarn(void *memory);
int CVodeSetMaxNumSteps(void *memory, long steps);
int CVode(void *memory, sunrealtype tout, N_Vector yout, sunrealtype *tret, int task);
void CVodeFree(void **memory);
#define CV_ADAMS 1
#define CV_BDF 2
#define CV_NORMAL 1
#define CV_ROOT_RETURN 2

/* --- the FMU's functions (FMI 2.0 and 3.0 Model Exchange) ---------------------------- */
typedef int (*SetTime)(void *, double);
typedef int (*SetStates)(void *, const double *, size_t);
typedef int (*GetStates)(void *, double *, size_t);   /* also derivatives, nominals */
typedef int (*Completed2)(void *, int, int *, int *);
typedef int (*Completed3)(void *, bool, bool *, bool *);
typedef int (*Instance)(void *);                        /* enterEventMode, ...TimeMode */
typedef struct {
    int newDiscreteStatesNeeded, terminateSimulation, nominalsOfContinuousStatesChanged,
        valuesOfContinuousStatesChanged, nextEventTimeDefined;
    double nextEventTime;
} EventInfo2;
typedef int (*NewDiscrete2)(void *, EventInfo2 *);
typedef int (*Update3)(void *, bool *, bool *, bool *, bool *, bool *, double *);

/* Convergence failures of the fixed-point iteration in one communication step beyond which
 * the plant counts as stiff (none in a non-stiff plant's run; hundreds a step in a stiff one) */
#define STIFF_FAILURES 10

/* Why me_step failed (MeStepper.failed). */
enum { ME_OK = 0, ME_CVODE = 1, ME_FMU = 2, ME_TERMINATED = 3 };

/* One Model Exchange FMU. native_library.py's MeMember mirrors this layout. */
typedef struct {
    int64_t fmi_version;
    void *instance;
    void *set_time, *set_states, *get_derivatives, *get_states, *get_nominals,
        *completed_step, *enter_event_mode, *update_discrete, *enter_continuous,
        *get_event_indicators;
    int64_t states;       /* its continuous states */
} MeMember;

/* One ME plant: an FMU, or several integrated together. native_library.py's MeStepper
 * mirrors this layout field by field. */
typedef struct {
    const MeMember *members;
    int64_t n_members;
    int64_t states;       /* the members' states, in order */
    double rtol;
    int64_t max_steps;
    int64_t failure;
    int (*feed)(void *);  /* the connections among the members (NULL: none); a status */
    void *feed_data;
    int64_t indicators;   /* the event indicators of a single member (0 for a group) */
    double next_event;    /* the next time event [s], NaN for none; updated here */
    /* set here */
    int64_t dirty;        /* re-initialize before the next step */
    int64_t failed;       /* ME_*: why the last step failed */
    int64_t status;       /* the failed call's FMI status or CVODE flag */
    int64_t member;       /* the member of the failed call, -1 for the feed */
    double time;          /* the time reached */
    int64_t rhs_calls;    /* right-hand sides evaluated (the bench's count) */
    int64_t stiff;        /* 1 once BDF took over from Adams */
    void *memory;         /* CVODE's in use: adams, then bdf */
    void *adams, *bdf;
    SUNContext context;
    N_Vector x, x0, abstol; /* the states, those at the step's start, the tolerances */
    SUNMatrix matrix;
    SUNLinearSolver solver;
    SUNNonlinearSolver fixed_point;
    int64_t fmu_failed;   /* a right-hand side's FMI call failed */
} MeStepper;

/* Each member's time and states from x (its slice), then the feed: 0, or the failing
 * status (m->member says whose). */
static int put_states(MeStepper *m, double t, const double *x)
{
    int code;
    for (int64_t k = 0; k < m->n_members; k++) {
        const MeMember *p = &m->members[k];
        m->member = k;
        if ((code = ((SetTime)p->set_time)(p->instance, t)) >= m->failure ||
            (code = ((SetStates)p->set_states)(p->instance, x, (size_t)p->states)) >=
                m->failure)
            return code;
        x += p->states;
    }
    m->member = -1;
    if (m->feed && (code = m->feed(m->feed_data)) >= m->failure)
        return code;
    return 0;
}

static int rhs(sunrealtype t, N_Vector y, N_Vector ydot, void *data)
{
    MeStepper *m = (MeStepper *)data;
    double *dx = N_VGetArrayPointer(ydot);
    int code;
    m->rhs_calls += 1;
    if ((code = put_states(m, t, N_VGetArrayPointer(y))) != 0)
        goto failed;
    for (int64_t k = 0; k < m->n_members; k++) {
        const MeMember *p = &m->members[k];
        m->member = k;
        if ((code = ((GetStates)p->get_derivatives)(p->instance, dx, (size_t)p->states)) >=
            m->failure)
            goto failed;
        dx += p->states;
    }
    return 0;
failed:
    m->fmu_failed = 1;
    m->status = code;
    return -1;
}

/* The event indicators at (t, y), for CVODE's root finding. */
static int roots(sunrealtype t, N_Vector y, sunrealtype *z, void *data)
{
    MeStepper *m = (MeStepper *)data;
    const MeMember *p = &m->members[0];
    int code;
    if ((code = put_states(m, t, N_VGetArrayPointer(y))) != 0 ||
        (code = ((GetStates)p->get_event_indicators)(p->instance, z,
                                                      (size_t)m->indicators)) >= m->failure) {
        m->fmu_failed = 1;
        m->status = code;
        return -1;
    }
    return 0;
}

static int64_t fail(MeStepper *m, int64_t why, int64_t status)
{
    m->failed = why;
    m->status = status;
    return m->failure;
}

/* the states and their absolute tolerances (rtol times each nominal) from the members */
static int load_states(MeStepper *m)
{
    int code;
    double *x = N_VGetArrayPointer(m->x), *atol = N_VGetArrayPointer(m->abstol);
    for (int64_t k = 0; k < m->n_members; k++) {
        const MeMember *p = &m->members[k];
        m->member = k;
        if ((code = ((GetStates)p->get_states)(p->instance, x, (size_t)p->states)) >=
                m->failure ||
            (code = ((GetStates)p->get_nominals)(p->instance, atol, (size_t)p->states)) >=
                m->failure)
            return code;
        x += p->states;
        atol += p->states;
    }
    atol = N_VGetArrayPointer(m->abstol);
    for (int64_t i = 0; i < m->states; i++)
        atol[i] = m->rtol * atol[i];
    return 0;
}

/* One CVODE of the method lmm from (t0, m->x), Adams with fixed-point iteration, BDF with
 * dense Newton: NULL if it cannot be made (m->failed and m->status say why). */
static void *integrator(MeStepper *m, int lmm, double t0)
{
    int code;
    void *memory = CVodeCreate(lmm, m->context);
    if (!memory) {
        fail(m, ME_CVODE, -1);
        return NULL;
    }
    if ((code = CVodeInit(memory, rhs, t0, m->x)) != 0 ||
        (code = CVodeSVtolerances(memory, m->rtol, m->abstol)) != 0 ||
        (code = lmm == CV_ADAMS ? CVodeSetNonlinearSolver(memory, m->fixed_point)
                                : CVodeSetLinearSolver(memory, m->solver, m->matrix)) != 0 ||
        (code = CVodeSetUserData(memory, m)) != 0 ||
        (code = CVodeSetMaxNumSteps(memory, (long)m->max_steps)) != 0 ||
        (m->indicators > 0 && ((code = CVodeRootInit(memory, (int)m->indicators, roots)) != 0 ||
                               (code = CVodeSetNoInactiveRootWarn(memory)) != 0))) {
        CVodeFree(&memory);
        fail(m, ME_CVODE, code);
        return NULL;
    }
    return memory;
}

/* Create CVODE for the FMU's current states; 0, or the failing status (m->failed). */
int64_t me_open(MeStepper *m, double t0)
{
    int code;
    m->memory = m->adams = m->bdf = NULL;
    m->failed = ME_OK;
    m->stiff = 0;
    if (SUNContext_Create(0, &m->context) != 0)
        return fail(m, ME_CVODE, -1);
    m->x = N_VNew_Serial(m->states, m->context);
    m->x0 = N_VNew_Serial(m->states, m->context);
    m->abstol = N_VNew_Serial(m->states, m->context);
    m->matrix = SUNDenseMatrix(m->states, m->states, m->context);
    if (!m->x || !m->x0 || !m->abstol || !m->matrix)
        return fail(m, ME_CVODE, -1);
    N_VEnableFusedOps_Serial(m->x, 1);  /* CVODE's vectors are clones of x: fewer calls */
    m->solver = SUNLinSol_Dense(m->x, m->matrix, m->context);
    m->fixed_point = SUNNonlinSol_FixedPoint(m->x, 0, m->context);
    if (!m->solver || !m->fixed_point)
        return fail(m, ME_CVODE, -1);
    if ((code = load_states(m)) != 0)
        return fail(m, ME_FMU, code);
    if (!(m->adams = integrator(m, CV_ADAMS, t0)) || !(m->bdf = integrator(m, CV_BDF, t0)))
        return m->failure;
    m->memory = m->adams;
    m->time = t0;
    m->dirty = 0;
    return 0;
}

void me_close(MeStepper *m)
{
    if (m->adams)
        CVodeFree(&m->adams);
    if (m->bdf)
        CVodeFree(&m->bdf);
    if (m->fixed_point)
        SUNNonlinSolFree(m->fixed_point);
    if (m->solver)
        SUNLinSolFree(m->solver);
    if (m->matrix)
        SUNMatDestroy(m->matrix);
    N_Vector *vectors[] = {&m->x, &m->x0, &m->abstol};
    for (int i = 0; i < 3; i++)
        if (*vectors[i]) {
            N_VDestroy(*vectors[i]);
            *vectors[i] = NULL;
        }
    if (m->context)
        SUNContext_Free(&m->context);
    m->memory = m->adams = m->bdf = NULL;
    m->fixed_point = NULL;
    m->solver = NULL;
    m->matrix = NULL;
    m->context = NULL;
}

/* The values just set into the stepper's FMUs, against those last set (`written`, kept
 * here): one that changed is an input jump, so CVODE re-initializes before the next step. */
static void me_watch(MeStepper *m, double *written, const double *values, int64_t count)
{
    for (int64_t i = 0; i < count; i++)
        if (written[i] != values[i]) {
            m->dirty = 1;
            written[i] = values[i];
        }
}

/* The states read back from the members and CVODE re-initialized at t: 0, or m->failure. */
static int64_t restart(MeStepper *m, double t)
{
    int code;
    if ((code = load_states(m)) != 0)
        return fail(m, ME_FMU, code);
    if ((code = CVodeReInit(m->memory, t, m->x)) != 0)
        return fail(m, ME_CVODE, code);
    m->dirty = 0;
    return 0;
}

/* A member's event mode, discrete states to a fixed point (the next time event with
 * them), continuous-time mode. */
static int64_t event_iteration(MeStepper *m, const MeMember *p)
{
    double next = NAN;
    bool time_defined = false;
    int code;
    if ((code = ((Instance)p->enter_event_mode)(p->instance)) >= m->failure)
        return fail(m, ME_FMU, code);
    for (;;) {
        bool needed, terminate;
        if (p->fmi_version == 3) {
            bool nominals, values;
            code = ((Update3)p->update_discrete)(p->instance, &needed, &terminate, &nominals,
                                                 &values, &time_defined, &next);
        } else {
            EventInfo2 info = {0, 0, 0, 0, 0, 0.0};
            code = ((NewDiscrete2)p->update_discrete)(p->instance, &info);
            needed = info.newDiscreteStatesNeeded;
            terminate = info.terminateSimulation;
            time_defined = info.nextEventTimeDefined;
            next = info.nextEventTime;
        }
        if (code >= m->failure)
            return fail(m, ME_FMU, code);
        if (terminate)
            return fail(m, ME_TERMINATED, 0);
        if (!needed)
            break;
    }
    m->next_event = time_defined ? next : NAN;
    if ((code = ((Instance)p->enter_continuous)(p->instance)) >= m->failure)
        return fail(m, ME_FMU, code);
    return 0;
}

/* The event iteration of every member (`only`: of those that asked), then the states
 * read back and CVODE restarted at t: 0, or m->failure. */
static int64_t after_events(MeStepper *m, double t, const bool *only)
{
    for (int64_t k = 0; k < m->n_members; k++) {
        m->member = k;
        if ((!only || only[k]) && event_iteration(m, &m->members[k]) != 0)
            return m->failure;
    }
    return restart(m, t);
}

/* Each member's completed integrator step; asked[k] if it asks for event mode, *any if
 * one does: 0, or m->failure. */
static int64_t completed_steps(MeStepper *m, bool *asked, bool *any)
{
    *any = false;
    for (int64_t k = 0; k < m->n_members; k++) {
        const MeMember *p = &m->members[k];
        int enter = 0, terminate = 0, code;
        m->member = k;
        if (p->fmi_version == 3) {
            bool enter3 = false, terminate3 = false;
            code = ((Completed3)p->completed_step)(p->instance, true, &enter3, &terminate3);
            enter = enter3;
            terminate = terminate3;
        } else {
            code = ((Completed2)p->completed_step)(p->instance, 1, &enter, &terminate);
        }
        if (code >= m->failure)
            return fail(m, ME_FMU, code);
        if (terminate)
            return fail(m, ME_TERMINATED, 0);
        asked[k] = enter;
        *any = *any || enter;
    }
    return 0;
}

static void copy_states(MeStepper *m, N_Vector from, N_Vector to)
{
    double *a = N_VGetArrayPointer(from), *b = N_VGetArrayPointer(to);
    for (int64_t i = 0; i < m->states; i++)
        b[i] = a[i];
}

/* CVODE from t to end in m->memory, not stepping past stop: its flag. Adams that fails to
 * converge more than STIFF_FAILURES times hands over to BDF, restarted where the step
 * ended; a step Adams cannot finish is redone by BDF from its start. */
static int integrate(MeStepper *m, double t, double end, double stop, double *reached)
{
    long before = 0, after = 0;
    int code;
    copy_states(m, m->x, m->x0);
    CVodeGetNumNonlinSolvConvFails(m->memory, &before);
    CVodeSetStopTime(m->memory, stop);
    m->fmu_failed = 0;
    code = CVode(m->memory, end, m->x, reached, CV_NORMAL);
    if (m->stiff || m->fmu_failed)
        return code;
    CVodeGetNumNonlinSolvConvFails(m->memory, &after);
    if (code >= 0 && after - before <= STIFF_FAILURES)
        return code;
    m->stiff = 1;
    m->memory = m->bdf;
    if (code >= 0) {      /* the step is done, to tolerance: BDF from the next one */
        int restarted = CVodeReInit(m->memory, *reached, m->x);
        return restarted != 0 ? restarted : code;
    }
    copy_states(m, m->x0, m->x);
    if ((code = CVodeReInit(m->memory, t, m->x)) != 0)
        return code;
    CVodeSetStopTime(m->memory, stop);
    return CVode(m->memory, end, m->x, reached, CV_NORMAL);
}

/* Integrate from t to t + h, not stepping past stop (>= t + h), the next time an input
 * may jump, through the events on the way: 0, or m->failure (m->failed and m->status say
 * why). */
int64_t me_step(MeStepper *m, double t, double h, double stop)
{
    double end = t + h, reached = t, *x = N_VGetArrayPointer(m->x);
    bool asked[m->n_members > 0 ? m->n_members : 1];
    int code;
    if (m->dirty) {   /* the inputs jumped, or a parameter: with indicators, an event */
        if (m->indicators > 0 ? after_events(m, t, NULL) != 0 : restart(m, t) != 0)
            return m->failure;
    }
    for (;;) {
        double slack = 1e-12 * fmax(1.0, fabs(end));   /* a time event this close is at end */
        bool timed = m->next_event > t && m->next_event < end - slack;   /* false for NaN */
        double target = timed ? m->next_event : end;
        int flag = integrate(m, t, target, timed ? target : stop, &reached);
        if (flag < 0)
            return m->fmu_failed ? fail(m, ME_FMU, m->status) : fail(m, ME_CVODE, flag);
        m->time = reached;
        if ((code = put_states(m, reached, x)) != 0)
            return fail(m, ME_FMU, code);
        bool any;
        if (completed_steps(m, asked, &any) != 0)
            return m->failure;
        if (flag == CV_ROOT_RETURN || m->next_event <= reached + slack) {  /* or a time event */
            if (after_events(m, reached, NULL) != 0)
                return m->failure;
        } else if (any && after_events(m, reached, asked) != 0) {
            return m->failure;
        }
        if (end - reached <= slack)
            return 0;
        t = reached;
    }
}
