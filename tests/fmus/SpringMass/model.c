/* SpringMass: m s'' = F − k s − d s', with the states as Dymola names them (mass.s, mass.v),
 * and the directional derivatives of its right-hand side, in every variable. */
#include "model_gen.h"

void model_derivatives(const double *v, double *dx)
{
    dx[STATE_mass_s] = v[VR_mass_v];
    dx[STATE_mass_v] = (v[VR_F] - v[VR_k] * v[VR_mass_s] - v[VR_d] * v[VR_mass_v]) / v[VR_m];
}

void model_directional_derivatives(const double *v, const double *dv, double *ddx)
{
    double force = v[VR_F] - v[VR_k] * v[VR_mass_s] - v[VR_d] * v[VR_mass_v];
    double dforce = dv[VR_F] - v[VR_k] * dv[VR_mass_s] - dv[VR_k] * v[VR_mass_s]
                    - v[VR_d] * dv[VR_mass_v] - dv[VR_d] * v[VR_mass_v];
    ddx[STATE_mass_s] = dv[VR_mass_v];
    ddx[STATE_mass_v] = dforce / v[VR_m] - force * dv[VR_m] / (v[VR_m] * v[VR_m]);
}
