/* SingleLinkManipulator equations: m l² θ'' = m g l sin θ − c ω + T + T_dist.
 * Variables, units and start values are declared in model.toml. */
#include <math.h>

#include "model_gen.h"

void model_derivatives(const double *v, double *dx)
{
    double inertia = v[VR_m] * v[VR_l] * v[VR_l];
    double torque = v[VR_m] * v[VR_g] * v[VR_l] * sin(v[VR_theta]) - v[VR_c] * v[VR_omega]
                    + v[VR_T] + v[VR_T_dist];
    dx[STATE_theta] = v[VR_omega];
    dx[STATE_omega] = torque / inertia;
}
