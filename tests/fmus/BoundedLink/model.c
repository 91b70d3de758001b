/* BoundedLink: m l² θ'' = m g l sin θ + T, defined only for |θ| <= theta_max. */
#include <math.h>

#include "model_gen.h"

void model_derivatives(const double *v, double *dx)
{
    dx[STATE_theta] = v[VR_omega];
    dx[STATE_omega] = (v[VR_m] * 9.8 * v[VR_l] * sin(v[VR_theta]) + v[VR_T])
                      / (v[VR_m] * v[VR_l] * v[VR_l]);
}

const char *model_domain_error(const double *v)
{
    return fabs(v[VR_theta]) > v[VR_theta_max] ? "theta is outside [-theta_max, theta_max]"
                                                 : NULL;
}
