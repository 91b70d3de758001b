/* MeOnlyLink: m l² q'' = m g l sin q + τ. */
#include <math.h>

#include "model_gen.h"

void model_derivatives(const double *v, double *dx)
{
    double inertia = v[VR_m_tip] * v[VR_l_link] * v[VR_l_link];
    dx[STATE_q] = v[VR_qd];
    dx[STATE_qd] = (v[VR_m_tip] * v[VR_g_acc] * v[VR_l_link] * sin(v[VR_q]) + v[VR_tau_motor])
                   / inertia;
}
