/* LinearDrive: J y'' = −c y' + k u; carriage x' = r y'. */
#include "model_gen.h"

void model_derivatives(const double *v, double *dx)
{
    dx[STATE_shaft_angle] = v[VR_shaft_speed];
    dx[STATE_shaft_speed] = (-v[VR_c] * v[VR_shaft_speed] + v[VR_k] * v[VR_drive_torque])
                            / v[VR_J];
    dx[STATE_carriage_position] = v[VR_pulley_radius] * v[VR_shaft_speed];
}
