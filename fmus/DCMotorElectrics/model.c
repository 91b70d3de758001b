/* DCMotorElectrics equations: L i' = U − R i − k w,  tau = k i.
 * Variables, units and start values are declared in model.toml. */
#include "model_gen.h"

void model_derivatives(const double *v, double *dx)
{
    dx[STATE_i] = (v[VR_U] - v[VR_R] * v[VR_i] - v[VR_k] * v[VR_w]) / v[VR_L];
}

void model_outputs(double *v)
{
    v[VR_tau] = v[VR_k] * v[VR_i];
}
