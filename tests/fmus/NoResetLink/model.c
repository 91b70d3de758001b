/* NoResetLink: m l² θ'' = m g l sin θ + T. */
#include <math.h>

#include "model_gen.h"

void model_derivatives(const double *v, double *dx)
{
    double inertia = v[VR_m] * v[VR_l] * v[VR_l];
    dx[STATE_theta_link] = v[VR_omega_link];
    dx[STATE_omega_link] = (v[VR_m] * v[VR_g] * v[VR_l] * sin(v[VR_theta_link])
                            + v[VR_torque_cmd]) / inertia;
}
