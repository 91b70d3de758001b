/* MillivoltMotor equations (U_mV in mV): (J + m l²) θ'' = m g l sin θ − damping ω + k i + tau_dist,
 *                        L i' = U − R i − k ω.
 * Variables, units and start values are declared in model.toml. */
#include <math.h>

#include "model_gen.h"

void model_derivatives(const double *v, double *dx)
{
    double inertia = v[VR_J] + v[VR_m] * v[VR_l] * v[VR_l];
    double torque = v[VR_m] * v[VR_g] * v[VR_l] * sin(v[VR_theta]) - v[VR_damping] * v[VR_omega]
                    + v[VR_k] * v[VR_i] + v[VR_tau_dist];
    dx[STATE_theta] = v[VR_omega];
    dx[STATE_omega] = torque / inertia;
    dx[STATE_i] = (1e-3 * v[VR_U_mV] - v[VR_R] * v[VR_i] - v[VR_k] * v[VR_omega]) / v[VR_L];
}

