/* InertiaWheelPendulum equations (Spong): the 2x2 mass matrix
 *   [d11 I2; I2 I2] [q1''; q2''] = [m̄ g sin q1 − c1 q1' + tau_dist; tau − c2 q2']
 * solved by Cramer's rule. Variables, units and start values are declared in model.toml. */
#include <math.h>

#include "model_gen.h"

void model_derivatives(const double *v, double *dx)
{
    double i2 = v[VR_I2];
    double d11 = v[VR_m1] * v[VR_lc1] * v[VR_lc1] + v[VR_m2] * v[VR_l1] * v[VR_l1] + v[VR_I1] + i2;
    double m_bar = v[VR_m1] * v[VR_lc1] + v[VR_m2] * v[VR_l1];
    double rhs1 = m_bar * v[VR_g] * sin(v[VR_theta1]) - v[VR_c1] * v[VR_omega1] + v[VR_tau_dist];
    double rhs2 = v[VR_tau] - v[VR_c2] * v[VR_omega2];
    double det = d11 * i2 - i2 * i2;     /* = I2 (d11 − I2) > 0 for physical parameters */
    dx[STATE_theta1] = v[VR_omega1];
    dx[STATE_omega1] = (i2 * rhs1 - i2 * rhs2) / det;
    dx[STATE_theta2] = v[VR_omega2];
    dx[STATE_omega2] = (d11 * rhs2 - i2 * rhs1) / det;
}
