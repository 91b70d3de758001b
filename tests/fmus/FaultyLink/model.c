/* FaultyLink: m l² θ'' = m g l sin θ + T, crashing (m > crash_above) or hanging (hang = 1)
 * in its equations on purpose, to test the isolation of code not ours. */
#include <math.h>
#include <signal.h>

#include "model_gen.h"

void model_derivatives(const double *v, double *dx)
{
    if (v[VR_m] > v[VR_crash_above])
        raise(SIGSEGV);
    if (v[VR_hang] > 0.5) {
        volatile unsigned long spin = 0;
        for (;;)
            spin++;
    }
    dx[STATE_theta] = v[VR_omega];
    dx[STATE_omega] = (v[VR_m] * v[VR_g] * v[VR_l] * sin(v[VR_theta]) + v[VR_T])
                      / (v[VR_m] * v[VR_l] * v[VR_l]);
}
