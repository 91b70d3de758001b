/* MillimetreSlider: m x'' = −d x' + F, x in mm: x_mm'' = (1000 F − d x_mm')/m. */
#include "model_gen.h"

void model_derivatives(const double *v, double *dx)
{
    dx[STATE_position_mm] = v[VR_speed_mm];
    dx[STATE_speed_mm] = (1000.0 * v[VR_push] - v[VR_d] * v[VR_speed_mm]) / v[VR_mass];
}
