/* DegreePendulum: m l² φ'' = m g l sin φ + M, with φ stored in degrees. */
#include <math.h>

#include "model_gen.h"

#define DEG_PER_RAD (180.0 / 3.14159265358979323846)

void model_derivatives(const double *v, double *dx)
{
    double phi = v[VR_phi_deg] / DEG_PER_RAD;
    double inertia = v[VR_mass] * v[VR_length] * v[VR_length];
    double torque = v[VR_mass] * v[VR_gravity] * v[VR_length] * sin(phi) + v[VR_M_in];
    dx[STATE_phi_deg] = v[VR_phi_dot_deg];
    dx[STATE_phi_dot_deg] = DEG_PER_RAD * torque / inertia;
}
