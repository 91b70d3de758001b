/* system.c - a system of FMUs as one plant, for the native engine.
 *
 * system_get, system_set and system_step have the signatures of fmi2GetReal,
 * fmi2SetReal and fmi2DoStep, on a System in place of an FMU instance, so that
 * closed_loop.c drives a system as it drives one FMU. Each runs a short program that
 * gpi_cosim/system/master.py (SystemPlant.native_program) writes from the system: get a
 * component's outputs into a buffer, set its inputs from it, convert a connection
 * (target = factor * source + offset), step a component. The program is the Python
 * master's own order of calls: the loop's reads and writes component by component, and
 * for a step each component's connected inputs fed, then its doStep, in step order (or,
 * Jacobi, every feed first).
 *
 * A Model Exchange component, or the coupled group of several, is one MeStepper of
 * me_stepper.c, stepped by OP_STEP_ME. It is re-initialized when a value set into one of
 * its members changed since the last set (the loop's input, a connection from a
 * Co-Simulation component), or after a parameter jump (native.py), as one ME FMU's. A
 * group's connections among its members are the `group` program, run at every
 * right-hand side.
 */
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

/* One component: its FMI version, instance and functions, and its ME stepper (or -1). */
typedef struct {
    int64_t fmi_version;
    void *instance, *get_real, *set_real, *do_step;
    int64_t stepper;
} Part;

/* The operations of a program: five int64 each, (op, part, count, refs, slot). */
enum { OP_GET = 1, OP_SET = 2, OP_CONVERT = 3, OP_STEP = 4, OP_STEP_ME = 5 };

/* native_library.py's System mirrors this layout. */
typedef struct {
    const Part *parts;
    const int64_t *read, *write, *step;   /* programs: OP_* rows, ended by op 0 */
    const int64_t *group;                 /* the ME group's inner connections */
    MeStepper *steppers;                  /* OP_STEP_ME's (count: which) */
    const uint32_t *refs;                 /* the value references the rows index */
    const double *factors;                /* CONVERT: factor, offset pairs */
    double *buffer;                       /* the values moved */
    double *written;                      /* the values last set into ME members, by slot */
    const int64_t *read_slots, *write_slots;  /* the loop's values in the buffer */
    int64_t failure;
    int64_t failed_part;                  /* the component of the failed call */
    int64_t failed_stepper;               /* the stepper of a failed OP_STEP_ME, or -1 */
    int64_t terminated;                   /* an FMI 3.0 doStep asked to terminate */
} System;

static int part_get(const Part *p, const uint32_t *refs, size_t n, double *values)
{
    if (p->fmi_version == 3)
        return ((int (*)(void *, const uint32_t *, size_t, double *, size_t))p->get_real)(
            p->instance, refs, n, values, n);
    return ((int (*)(void *, const uint32_t *, size_t, double *))p->get_real)(
        p->instance, refs, n, values);
}

static int part_set(const Part *p, const uint32_t *refs, size_t n, const double *values)
{
    if (p->fmi_version == 3)
        return ((int (*)(void *, const uint32_t *, size_t, const double *, size_t))
                p->set_real)(p->instance, refs, n, values, n);
    return ((int (*)(void *, const uint32_t *, size_t, const double *))p->set_real)(
        p->instance, refs, n, values);
}

static int part_step(System *s, const Part *p, double t, double h)
{
    if (p->fmi_version == 3) {
        bool event = false, terminate = false, early = false;
        double last = t;
        int code = ((int (*)(void *, double, double, bool, bool *, bool *, bool *, double *))
                    p->do_step)(p->instance, t, h, true, &event, &terminate, &early, &last);
        if (code < s->failure && terminate) {
            s->terminated = 1;
            return (int)s->failure;
        }
        return code;
    }
    return ((int (*)(void *, double, double, int))p->do_step)(p->instance, t, h, 1);
}

/* Run a program from t by h (h used by OP_STEP only); 0, or the failing status. The sets
 * into ME members are watched for jumps unless `inner` (the group's own connections). */
static int run(System *s, const int64_t *op, double t, double h, bool inner)
{
    for (; op[0] != 0; op += 5) {
        const Part *p = &s->parts[op[1]];
        int code = 0;
        if (op[0] == OP_GET)
            code = part_get(p, &s->refs[op[3]], (size_t)op[2], &s->buffer[op[4]]);
        else if (op[0] == OP_SET) {
            if (p->stepper >= 0 && !inner)   /* an input jump re-initializes its stepper */
                me_watch(&s->steppers[p->stepper], &s->written[op[4]], &s->buffer[op[4]],
                         op[2]);
            code = part_set(p, &s->refs[op[3]], (size_t)op[2], &s->buffer[op[4]]);
        }
        else if (op[0] == OP_CONVERT)   /* buffer[slot] = factor * buffer[count] + offset */
            s->buffer[op[4]] = s->factors[2 * op[3]] * s->buffer[op[2]] +
                               s->factors[2 * op[3] + 1];
        else if (op[0] == OP_STEP)
            code = part_step(s, p, t, h);
        else if (op[0] == OP_STEP_ME) {
            MeStepper *m = &s->steppers[op[2]];
            if ((code = (int)me_step(m, t, h, t + h)) >= s->failure) {
                s->failed_stepper = op[2];   /* its member, or the feed's failed_part */
                return code;
            }
        }
        if (code >= s->failure) {
            s->failed_part = op[1];
            return code;
        }
    }
    return 0;
}

/* The ME group's feed (MeStepper.feed): its inner connections. */
int system_feed(void *system)
{
    System *s = (System *)system;
    return run(s, s->group, 0.0, 0.0, true);
}

int system_get(void *system, const uint32_t *refs, size_t n, double *values)
{
    System *s = (System *)system;
    int code = run(s, s->read, 0.0, 0.0, false);
    (void)refs;
    for (size_t k = 0; k < n; k++)
        values[k] = s->buffer[s->read_slots[k]];
    return code;
}

int system_set(void *system, const uint32_t *refs, size_t n, const double *values)
{
    System *s = (System *)system;
    (void)refs;
    for (size_t k = 0; k < n; k++)
        s->buffer[s->write_slots[k]] = values[k];
    return run(s, s->write, 0.0, 0.0, false);
}

int system_step(void *system, double t, double h, int no_set_state)
{
    (void)no_set_state;
    return run((System *)system, ((System *)system)->step, t, h, false);
}
