/* FeedthroughGain: x' = u, y = k u (direct feedthrough). */
#include "model_gen.h"

void model_derivatives(const double *v, double *dx)
{
    dx[STATE_x] = v[VR_u];
}

void model_outputs(double *v)
{
    v[VR_y] = v[VR_k] * v[VR_u];
}
