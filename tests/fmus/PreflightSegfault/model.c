/* PreflightSegfault: a double integrator that crashes the process at t > crash_time. */
#include <signal.h>

#include "model_gen.h"

void model_derivatives(const double *v, double *dx)
{
    if (v[VR_time] > v[VR_crash_time]) raise(SIGSEGV);
    dx[STATE_angle] = v[VR_rate];
    dx[STATE_rate] = v[VR_torque];
}
