/* Fmi3OnlyArm: m l² q'' = m g l sin q − b_v q' + u, with the speed stored in rpm. */
#include <math.h>

#include "model_gen.h"

#define RAD_S_PER_RPM (2.0 * 3.14159265358979323846 / 60.0)

void model_derivatives(const double *v, double *dx)
{
    double omega = v[VR_speed] * RAD_S_PER_RPM;
    double inertia = v[VR_arm_mass] * v[VR_arm_length] * v[VR_arm_length];
    double torque = v[VR_arm_mass] * v[VR_gravity] * v[VR_arm_length] * sin(v[VR_angle])
                    - v[VR_friction] * omega + v[VR_u_motor];
    dx[STATE_angle] = omega;
    dx[STATE_speed] = torque / inertia / RAD_S_PER_RPM;
}
