/* FlexibleJointManipulator equations (Spong), no damping:
 *   I q1'' = m g l sin q1 − K (q1 − q2) + tau_dist      (link)
 *   J q2'' = K (q1 − q2) + tau                          (motor)
 * Variables, units and start values are declared in model.toml. */
#include <math.h>

#include "model_gen.h"

void model_derivatives(const double *v, double *dx)
{
    double spring = v[VR_K] * (v[VR_q1] - v[VR_q2]);
    double link = v[VR_m] * v[VR_g] * v[VR_l] * sin(v[VR_q1]) - spring + v[VR_tau_dist];
    dx[STATE_q1] = v[VR_w1];
    dx[STATE_w1] = link / v[VR_I];
    dx[STATE_q2] = v[VR_w2];
    dx[STATE_w2] = (spring + v[VR_tau]) / v[VR_J];
}

/* The link's acceleration and jerk: d/dt of I q1'' = m g l sin q1 − K (q1 − q2) + tau_dist,
 * with tau_dist held (its rate is not known here). */
void model_outputs(double *v)
{
    v[VR_a1] = v[VR_der_w1];
    v[VR_j1] = (v[VR_m] * v[VR_g] * v[VR_l] * cos(v[VR_q1]) * v[VR_w1]
                - v[VR_K] * (v[VR_w1] - v[VR_w2])) / v[VR_I];
}
