/* LeakyLink: a double integrator whose equations leak 100 kB per call at t = 0. */
#include <stdlib.h>
#include <string.h>

#include "model_gen.h"

#define LEAK_BYTES (100 * 1024)

static void *volatile last_leak; /* the pointer escapes, so the compiler keeps the malloc */

void model_derivatives(const double *v, double *dx)
{
    if (v[VR_time] == 0.0) {
        char *lost = malloc(LEAK_BYTES);
        if (lost) memset(lost, 1, LEAK_BYTES); /* touched, so it counts in the RSS */
        last_leak = lost;                      /* the previous block is lost for good */
    }
    dx[STATE_angle] = v[VR_rate];
    dx[STATE_rate] = v[VR_torque];
}
